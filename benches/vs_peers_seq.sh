#!/usr/bin/env bash
# rmap against Bonxai on sequences of scans: does a map that grows keep the one-frame ratios?
# One fresh process per run, the tools alternating round by round, three inputs per round:
#
#   kitti1  the KITTI frame 000000 alone (the one-frame baseline, measured in the same rounds)
#   kitti3  the frames 000000, 000001, 000002: `rmap insert a.bin b.bin c.bin`, each frame in its
#           own sensor frame from (0,0,0) (KITTI .bin files carry no pose; the three overlap
#           and the map grows by the car's motion, about a metre a frame)
#   uos3    the three 3DTK scans of ../shared/data/uos_3dtk, placed by their .pose files
#
#   bash benches/vs_peers_seq.sh [RES] [ROUNDS]        (defaults 0.1 m, 5 rounds)
#
# Bonxai inserts exactly the points and origins rmap inserts: the export_scans example writes
# them once per input as rmap's readers give them (metres, world frame), and
# benches/peers/bonxai_seq.cpp (built by benches/peers/build.sh against $PEERS_DIR, default
# ../shared/peers, with the flags of its one-frame driver) inserts them scan by scan into one
# ProbabilisticMap, timing insertPointCloud alone. Bonxai is given --maxrange 1000 (rmap's
# default is no maximum range; export_scans prints the farthest point of each scan, well
# within it). rmap runs with --octomap-arith (OctoMap's cells exactly), hash and octree, 1 and
# 2 threads, and on one thread also with --discretize: Bonxai casts one ray per distinct
# endpoint cell (ProbabilisticMap::addHitPoint queues a cell's ray only for its first point in
# a scan), which is OctoMap's discretized insertion, so `+discretize` is the like-for-like row
# (its rays start at the endpoint cell's centre, Bonxai's integer walk at the cell's index).
# OCTOMAP=1 adds OctoMap (the octomap_insert example: minutes per round).
#
# Prints the CSV rows of every run, then per input the medians and the ratios against
# Bonxai's median insertion time. A tool that fails or prints anything malformed, or two
# tools that read different scans or point counts, stop the run with exit 1.
# Each timed run of Bonxai and rmap follows an untimed run of the same command (WARMUP=0 turns
# that off; why: vs_peers_lib.sh, `timed`).
set -euo pipefail
. "$(dirname "$0")/paths.sh"
. "$(dirname "$0")/timing.sh"
. "$(dirname "$0")/vs_peers_lib.sh"
res=${1:-0.1}
rounds=${2:-5}
octomap=${OCTOMAP:-0}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

bonxai_seq=$target/peers/bonxai_seq
if [ ! -x "$bonxai_seq" ] || [ "$root/benches/peers/bonxai_seq.cpp" -nt "$bonxai_seq" ]; then
  mkdir -p "$target/peers"
  sh "$root/benches/peers/build.sh" "$target/peers"
fi
cargo build --release -q --manifest-path "$root/Cargo.toml" --bin rmap
cargo build --release -q --manifest-path "$root/Cargo.toml" -p rmap-io --example export_scans
[ "$octomap" = 0 ] ||
  cargo build --release -q --manifest-path "$root/Cargo.toml" -p rmap-octomap --example octomap_insert

k=$data/lidar/kitti_velodyne_00000
cases="kitti1 kitti3 uos3"
# The inputs of each case, as rmap insert takes them.
inputs() {
  case $1 in
    kitti1) echo "${k}0.bin" ;;
    kitti3) echo "${k}0.bin ${k}1.bin ${k}2.bin" ;;
    uos3) echo "$data/uos_3dtk" ;;
  esac
}
# octomap_insert takes one input: the three frames as a folder (read in natural order, one
# scan per file, each from its own origin, as rmap reads the three files).
mkdir "$work/kitti3"
ln -s "${k}0.bin" "${k}1.bin" "${k}2.bin" "$work/kitti3/"
octomap_input() {
  case $1 in
    kitti3) echo "$work/kitti3" ;;
    *) inputs "$1" ;;
  esac
}

for c in $cases; do
  # shellcheck disable=SC2046 # a list of paths without spaces
  "$target/release/examples/export_scans" "$work/$c.scans" $(inputs "$c") 2>"$work/$c.export" ||
    { cat "$work/$c.export" >&2; peers_die "export_scans failed on $c"; }
  sed "s/^/# $c: /" "$work/$c.export"
  "$bonxai_seq" "$work/$c.scans" --res "$res" --maxrange 1000 --count-rays >"$work/out" ||
    peers_die "bonxai_seq --count-rays failed on $c"
  vals=$(json_fields "$work/out" points rays) || peers_die "malformed output of bonxai_seq --count-rays"
  read -r pts rays <<<"$vals"
  echo "# $c: Bonxai casts $rays rays (one per distinct endpoint cell of a scan) for $pts points at $res m"
done

echo "case,tool,structure,threads,wall_s,peak_rss_kib,insert_s,occupied,free,scans,points"
for _ in $(seq "$rounds"); do
  for c in $cases; do
    bonxai_row "$work/$c.rows" "$bonxai_seq" "$work/$c.scans" --res "$res" --maxrange 1000 | sed "s/^/$c,/"
    [ "$octomap" = 0 ] || octomap_row "$work/$c.rows" "$(octomap_input "$c")" "$res" | sed "s/^/$c,/"
    for s in hash octree; do
      for t in 1 2; do
        # shellcheck disable=SC2046
        rmap_row "$work/$c.rows" "$s" "$t" "$res" "" $(inputs "$c") | sed "s/^/$c,/"
      done
      # shellcheck disable=SC2046
      rmap_row "$work/$c.rows" "$s" 1 "$res" --discretize $(inputs "$c") | sed "s/^/$c,/"
    done
  done
done

for c in $cases; do
  echo
  echo "# $c at $res m, $rounds rounds"
  summarize "$work/$c.rows"
done
