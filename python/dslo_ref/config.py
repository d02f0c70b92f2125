"""The model config (docs/layer_graph.md, "Model config"): defaults, a small test config, and the
validity rule every reader applies."""
from __future__ import annotations

import copy
import json

DEFAULT_CONFIG = {
    "num_points": 8192,
    "sample_seed": 0,
    "preprocess": {"ground_y_max": 1.1, "crop_abs_x": 30.0, "crop_abs_z": 30.0},
    "levels": [
        {"points": 2048, "k": 32, "grouping": "knn", "radius": 0.0},
        {"points": 1024, "k": 32, "grouping": "knn", "radius": 0.0},
        {"points": 256, "k": 16, "grouping": "knn", "radius": 0.0},
        {"points": 64, "k": 16, "grouping": "knn", "radius": 0.0},
    ],
    "coarse_cv": {"k_query": 32, "k_self": 4},
    "refine_cv": {"k_query": 6, "k_self": 4},
    "coarse_sa_k": 16,
    "upconv_k": 8,
    "relay_k": 4,
}

# A small config for the stage-by-stage golden vectors and fast tests: same graph, fewer points.
SMALL_CONFIG = {
    "num_points": 1024,
    "sample_seed": 0,
    "preprocess": {"ground_y_max": 1.1, "crop_abs_x": 30.0, "crop_abs_z": 30.0},
    "levels": [
        {"points": 256, "k": 16, "grouping": "knn", "radius": 0.0},
        {"points": 128, "k": 16, "grouping": "knn", "radius": 0.0},
        {"points": 64, "k": 8, "grouping": "knn", "radius": 0.0},
        {"points": 32, "k": 8, "grouping": "knn", "radius": 0.0},
    ],
    "coarse_cv": {"k_query": 16, "k_self": 4},
    "refine_cv": {"k_query": 6, "k_self": 4},
    "coarse_sa_k": 8,
    "upconv_k": 8,
    "relay_k": 4,
}

CONFIGS = {"full": DEFAULT_CONFIG, "small": SMALL_CONFIG}

_TOP_KEYS = {"num_points", "sample_seed", "preprocess", "levels", "coarse_cv", "refine_cv",
             "coarse_sa_k", "upconv_k", "relay_k"}


def get_config(name: str = "full") -> dict:
    """A deep copy of a named config ("full" = the default of layer_graph.md, or "small")."""
    return copy.deepcopy(CONFIGS[name])


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def validate_config(cfg: dict) -> None:
    """Raises ValueError naming the first violation of the layer graph's validity rule."""
    if set(cfg) != _TOP_KEYS:
        raise ValueError(f"config keys {sorted(cfg)} != {sorted(_TOP_KEYS)}")
    if set(cfg["preprocess"]) != {"ground_y_max", "crop_abs_x", "crop_abs_z"}:
        raise ValueError("config.preprocess keys")
    for key in ("num_points", "sample_seed", "coarse_sa_k", "upconv_k", "relay_k"):
        if not _is_int(cfg[key]):
            raise ValueError(f"config.{key} must be an integer")
    if not 0 <= cfg["sample_seed"] < 2**32:
        raise ValueError("config.sample_seed must be in [0, 2^32)")
    levels = cfg["levels"]
    if len(levels) != 4:
        raise ValueError("config.levels must have 4 entries")
    sizes = [cfg["num_points"]]
    for i, lv in enumerate(levels):
        if set(lv) != {"points", "k", "grouping", "radius"}:
            raise ValueError(f"config.levels[{i}] keys")
        if not (_is_int(lv["points"]) and _is_int(lv["k"])):
            raise ValueError(f"config.levels[{i}] points/k must be integers")
        if lv["grouping"] not in ("knn", "ball"):
            raise ValueError(f"config.levels[{i}].grouping must be knn or ball")
        if lv["grouping"] == "ball" and not lv["radius"] > 0:
            raise ValueError(f"config.levels[{i}].radius must be > 0 for ball grouping")
        if not 1 <= lv["points"] <= sizes[-1]:
            raise ValueError(f"config.levels[{i}].points must be in [1, {sizes[-1]}]")
        if not 1 <= lv["k"] <= sizes[-1]:
            raise ValueError(f"config.levels[{i}].k must be in [1, {sizes[-1]}]")
        sizes.append(lv["points"])
    n2, n3 = levels[2]["points"], levels[3]["points"]
    smallest_ref = min(lv["points"] for lv in levels)
    checks = [
        # (value, size of the set it searches, name)
        (cfg["coarse_cv"]["k_query"], n2, "coarse_cv.k_query"),
        (cfg["coarse_cv"]["k_self"], n2, "coarse_cv.k_self"),
        (cfg["refine_cv"]["k_query"], smallest_ref, "refine_cv.k_query"),
        (cfg["refine_cv"]["k_self"], smallest_ref, "refine_cv.k_self"),
        (cfg["coarse_sa_k"], n2, "coarse_sa_k"),
        # upconv searches level l+1 for l = 2, 1, 0: the smallest is level 3.
        (cfg["upconv_k"], n3, "upconv_k"),
        (cfg["relay_k"], n3, "relay_k"),
    ]
    for value, size, name in checks:
        if not _is_int(value) or not 1 <= value <= size:
            raise ValueError(f"config.{name} = {value} must be an integer in [1, {size}]")


def config_to_json(cfg: dict) -> str:
    """Compact JSON with a fixed key order (the writer's output is unique for a config)."""
    return json.dumps(cfg, separators=(",", ":"), sort_keys=False)
