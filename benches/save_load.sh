#!/usr/bin/env bash
# Saving and loading maps as users run them: `rmap insert`, `rmap insert --out map.rmap`, then
# `rmap query map.rmap --at 10,0,0`, one fresh process each, the steps alternating round by
# round so that load drifts hit all of them alike.
#
#   bash benches/save_load.sh [INPUT] [RES] [ROUNDS] [STRUCTURES] [THREADS]
#
# Defaults: the KITTI frame in $RMAP_DATA (else ../shared/data), 0.1 m, 3 rounds,
# "hash octree kdtree rtree", 2 threads. RMAP_BIN names the binary to time (default: a release
# build of this checkout); RMAP_OLD names a second binary (an older release) that runs in the
# same rounds, so that the two can be compared within one run.
#
# Prints one CSV row per run (wall seconds and peak RSS of the process, the insertion time
# alone from --metrics, the map file's bytes), then per binary and structure the medians and
# the targets' ratios: --out's wall and RSS over the insertion alone's, the query's wall over
# the insertion's time (insertion alone, and the whole insert process).
set -euo pipefail
. "$(dirname "$0")/paths.sh"
. "$(dirname "$0")/timing.sh"
input=${1:-$data/lidar/kitti_velodyne_000000.bin}
res=${2:-0.1}
rounds=${3:-3}
structures=${4:-hash octree kdtree rtree}
threads=${5:-2}
if [ -z "${RMAP_BIN:-}" ]; then
  cargo build --release -q --manifest-path "$root/Cargo.toml" --bin rmap
  RMAP_BIN=$target/release/rmap
fi
bins="new=$RMAP_BIN"
[ -n "${RMAP_OLD:-}" ] && bins="old=$RMAP_OLD $bins"
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
rows=$work/rows.csv
# Wall (microsecond clock) and peak RSS into $work/time: benches/timing.sh.
timed() { timed_run /dev/null "$@"; }
echo "binary,structure,step,wall_s,peak_rss_kib,insert_s,file_bytes"
for _ in $(seq "$rounds"); do
  for s in $structures; do
    for b in $bins; do
      name=${b%%=*} bin=${b#*=}
      flags=(insert "$input" --res "$res" --structure "$s" --threads "$threads" --octomap-arith)
      rm -f "$work/m.csv"
      timed "$bin" "${flags[@]}" --metrics "$work/m.csv"
      read -r wall rss <"$work/time"
      ins=$(tail -n 1 "$work/m.csv" | cut -d, -f8)
      echo "$name,$s,insert,$wall,$rss,$ins," | tee -a "$rows"
      rm -f "$work/m.csv" "$work/map.rmap"
      timed "$bin" "${flags[@]}" --metrics "$work/m.csv" --out "$work/map.rmap"
      read -r wall rss <"$work/time"
      ins=$(tail -n 1 "$work/m.csv" | cut -d, -f8)
      echo "$name,$s,out,$wall,$rss,$ins,$(stat -c %s "$work/map.rmap")" | tee -a "$rows"
      timed "$bin" query "$work/map.rmap" --at 10,0,0
      read -r wall rss <"$work/time"
      echo "$name,$s,query,$wall,$rss,," | tee -a "$rows"
    done
  done
done
echo
echo "binary,structure,insert_wall,insert_s,insert_rss_kib,out_wall,out_rss_kib,file_bytes,query_wall,query_rss_kib,out_wall/insert_wall,out_rss/insert_rss,query_wall/insert_s,query_wall/insert_wall"
awk -F, '
  function median(key,   n, i, j, t, a) {
    n = split(vals[key], a, " ")
    for (i = 1; i <= n; i++) for (j = i + 1; j <= n; j++) if (a[j] + 0 < a[i] + 0) { t = a[i]; a[i] = a[j]; a[j] = t }
    return n % 2 ? a[(n + 1) / 2] : (a[n / 2] + a[n / 2 + 1]) / 2
  }
  {
    k = $1 "," $2 "," $3
    vals[k ",wall"] = vals[k ",wall"] " " $4
    vals[k ",rss"] = vals[k ",rss"] " " $5
    if ($6 != "") vals[k ",ins"] = vals[k ",ins"] " " $6
    if ($7 != "") vals[k ",bytes"] = vals[k ",bytes"] " " $7
    if (!(($1 "," $2) in seen)) { seen[$1 "," $2] = 1; order[++n] = $1 "," $2 }
  }
  END {
    for (i = 1; i <= n; i++) {
      c = order[i]
      iw = median(c ",insert,wall"); is = median(c ",insert,ins"); ir = median(c ",insert,rss")
      ow = median(c ",out,wall"); orss = median(c ",out,rss"); fb = median(c ",out,bytes")
      qw = median(c ",query,wall"); qr = median(c ",query,rss")
      printf "%s,%.3f,%.3f,%d,%.3f,%d,%d,%.3f,%d,%.2f,%.2f,%.2f,%.2f\n", c, iw, is, ir, ow, orss, fb, qw, qr,
        ow / iw, orss / ir, qw / is, qw / iw
    }
  }' "$rows"
