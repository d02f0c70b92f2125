"""python/pyproject.toml declares what the dslo_* packages import, and scripts/requirements.txt
lists the same requirements."""
import ast
import re
import sys
from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")   # Python >= 3.11

ROOT = Path(__file__).resolve().parents[2]
PYPROJECT = tomllib.loads((ROOT / "python" / "pyproject.toml").read_text())["project"]
# Import name -> distribution name, where they differ.
DISTRIBUTION = {"kiss_icp": "kiss-icp"}
# This repository's own modules: the dslo_* packages, and `dslo`, the C++ library's bindings
# (bindings/python, their own distribution, installed by scripts/install_bindings.sh). The
# trainer imports `dslo` only when asked to (native selection, fused BatchNorm) and runs without
# it, so it is no requirement of pyproject.toml.
FIRST_PARTY = {"dslo"}


def _name(requirement: str) -> str:
    return re.split(r"[\s<>=!~;\[]", requirement, maxsplit=1)[0].lower().replace("_", "-")


def _requirements_txt():
    lines = (ROOT / "scripts" / "requirements.txt").read_text().splitlines()
    return {line.split("#")[0].strip() for line in lines} - {""}


def test_requirements_txt_lists_the_pyproject_requirements():
    extras = PYPROJECT["optional-dependencies"]
    assert set(extras["all"]) == set(extras["sim"]) | set(extras["train"]) | set(extras["test"])
    assert _requirements_txt() == set(PYPROJECT["dependencies"]) | set(extras["all"])


def _third_party_imports(package: Path):
    found = set()
    for path in package.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                first_party = top.startswith("dslo_") or top in FIRST_PARTY
                if top not in sys.stdlib_module_names and not first_party:
                    found.add(DISTRIBUTION.get(top, top))
    return found


@pytest.mark.parametrize("package, extra", [("dslo_ref", None), ("dslo_sim", "sim"),
                                            ("dslo_train", "train")])
def test_every_import_is_declared(package, extra):
    declared = {_name(r) for r in PYPROJECT["dependencies"]}
    if extra:
        declared |= {_name(r) for r in PYPROJECT["optional-dependencies"][extra]}
    assert _third_party_imports(ROOT / "python" / package) <= declared
