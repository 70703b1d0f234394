#!/bin/sh
# Builds benches/peers/bonxai_seq.cpp (a sequence of scans into Bonxai::ProbabilisticMap) as
# ../shared/peers/build.sh builds its one-frame driver: the same unmodified bonxai_core and
# bonxai_map, the same compiler flags.
# Usage: benches/peers/build.sh OUT_DIR   (PEERS_DIR: the peers folder, default ../shared/peers)
set -e
here=$(cd "$(dirname "$0")" && pwd)
out=${1:?usage: build.sh OUT_DIR}
peers=${PEERS_DIR:-$here/../../../shared/peers}
bonxai=$peers/bonxai
[ -d "$bonxai/bonxai_map" ] || { echo "build.sh: no Bonxai in $peers (set PEERS_DIR)" >&2; exit 1; }
[ -f /usr/include/eigen3/Eigen/Core ] || { echo "build.sh: needs libeigen3-dev" >&2; exit 1; }
g++ -O3 -march=native -std=c++17 -DNDEBUG -I"$bonxai/bonxai_core/include" -I"$bonxai/bonxai_map/include" \
    -o "$out/bonxai_seq" "$here/bonxai_seq.cpp" "$bonxai/bonxai_map/src/probabilistic_map.cpp"
