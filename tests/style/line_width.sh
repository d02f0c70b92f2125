#!/usr/bin/env bash
# The C++ line width of .clang-format (100 columns) holds in every C++ file of the project.
#   tests/style/line_width.sh SOURCE_DIR
set -euo pipefail
root=${1:?usage: line_width.sh SOURCE_DIR}
limit=100
mapfile -t files < <(cd "$root" && find include kernels src tools tests bench bindings \
  \( -name '*.cpp' -o -name '*.hpp' \) -not -path '*/build*' | sort)
((${#files[@]} > 0)) || { echo "no C++ files found under $root" >&2; exit 1; }
long=$(cd "$root" && awk -v limit="$limit" 'length > limit { print FILENAME ":" FNR ": " length " columns" }' "${files[@]}")
if [[ -n "$long" ]]; then
  echo "lines longer than $limit columns (clang-format -i FILE fixes them):"
  echo "$long"
  exit 1
fi
echo "${#files[@]} C++ files, no line longer than $limit columns"
