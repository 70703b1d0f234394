#!/usr/bin/env bash
# rmap against its peers, OctoMap and Bonxai, on one KITTI frame: one fresh process per run,
# the tools alternating round by round so that load drifts hit all of them alike.
#
#   bash benches/vs_peers.sh [KITTI.bin] [RES] [ROUNDS]
#
# Defaults: the KITTI frame in $RMAP_DATA (else ../shared/data), 0.1 m, 5 rounds. Bonxai's
# driver is built by ../shared/peers/build.sh (PEERS_DIR) into $BONXAI_DIR (default: a
# temporary folder; set BONXAI_DIR to reuse a build). OctoMap runs through the octomap_insert
# example (liboctomap-dev). rmap runs with --octomap-arith, so it marks exactly OctoMap's
# cells; Bonxai's own integer ray walk visits fewer free cells (the counts are printed beside
# it). Sequences of scans (three KITTI frames, the 3DTK scans): benches/vs_peers_seq.sh.
#
# Prints one CSV row per run (wall seconds and peak RSS of the whole process, the insertion
# time alone, the cell counts, the scans and points read), then per configuration the medians
# and the ratios against Bonxai's median insertion time. A tool that fails or prints anything
# malformed stops the run with exit 1.
# Each timed run of Bonxai and rmap follows an untimed run of the same command (WARMUP=0 turns
# that off; why: vs_peers_lib.sh, `timed`).
set -euo pipefail
. "$(dirname "$0")/paths.sh"
. "$(dirname "$0")/timing.sh"
. "$(dirname "$0")/vs_peers_lib.sh"
input=${1:-$data/lidar/kitti_velodyne_000000.bin}
res=${2:-0.1}
rounds=${3:-5}
peers=${PEERS_DIR:-$root/../shared/peers}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
bonxai_dir=${BONXAI_DIR:-$work}
[ -x "$bonxai_dir/bonxai_bench" ] || { mkdir -p "$bonxai_dir" && sh "$peers/build.sh" "$bonxai_dir" >/dev/null; }

cargo build --release -q --manifest-path "$root/Cargo.toml" --bin rmap
cargo build --release -q --manifest-path "$root/Cargo.toml" -p rmap-octomap --example octomap_insert

rows=$work/rows.csv
echo "tool,structure,threads,wall_s,peak_rss_kib,insert_s,occupied,free,scans,points"
for _ in $(seq "$rounds"); do
  bonxai_row "$rows" "$bonxai_dir/bonxai_bench" "$input" --res "$res" --maxrange 1000
  octomap_row "$rows" "$input" "$res"
  for s in hash octree; do
    for t in 1 2; do
      rmap_row "$rows" "$s" "$t" "$res" "" "$input"
    done
  done
done

echo
summarize "$rows"
