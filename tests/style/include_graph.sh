#!/usr/bin/env bash
# The include graph has one direction: kernels <- kernels/layers <- src/network <- src/model,
# src/odometry <- tools; kernels <- src/refine <- src/odometry; and src/weights (the file format)
# knows nothing of the network. The Python bindings (bindings/) use the public headers and the
# selection kernels only.
#   tests/style/include_graph.sh SOURCE_DIR
set -euo pipefail
root=${1:?usage: include_graph.sh SOURCE_DIR}
cd "$root"
status=0
# forbid FOLDER REGEX WHY: no project include in FOLDER's files may match REGEX.
forbid() {
  local folder=$1 pattern=$2 why=$3 hits
  hits=$(grep -rnE "#include \"($pattern)" "$folder" --include='*.cpp' --include='*.hpp' || true)
  if [[ -n "$hits" ]]; then
    echo "$why:"
    echo "$hits"
    status=1
  fi
}
# kernels/ (outside kernels/layers) includes only kernels/.
for f in kernels/*.hpp kernels/*.cpp; do
  if grep -nE '#include "(network|model|odometry|weights|common|dslo)/' "$f"; then
    echo "$f: a kernel includes something above it"
    status=1
  fi
  if grep -nE '#include "kernels/layers/' "$f"; then echo "$f: a kernel includes a layer"; status=1; fi
done
forbid kernels/layers 'network/|model/|odometry/|weights/|common/' 'kernels/layers includes only kernels'
forbid src/weights 'network/|model/|odometry/|kernels/' 'the file format knows nothing of the network'
forbid src/network 'model/|odometry/|common/|refine/' 'the network does not include the stream, the refinement or the tools'
forbid src/refine 'network/|model/|odometry/|weights/|common/' 'the refinement depends on the kernels and the public headers only'
forbid src 'common/|synth/|run/|eval/' 'the library does not include the tools'
forbid bindings 'network/|model/|odometry/|weights/|refine/|common/|synth/|run/|eval/|kernels/layers/' 'the bindings use the public headers and the kernels only'
forbid include/dslo 'network/|model/|odometry/|weights/|kernels/' 'the public headers include only public headers'
((status == 0)) && echo "include graph: one direction"
exit $status
