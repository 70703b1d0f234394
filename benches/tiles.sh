#!/bin/sh
# sh benches/tiles.sh  (after cargo build --release --bin rmap; RMAP_DATA as for the tests)
# The three KITTI frames at 0.1 m on hash: peak memory (/usr/bin/time) of the whole map, of one
# frame and of each of 8 tiles; the wall time of one process against 8 tiles run 2 at a time
# (xargs -P 2); then the merge, checked byte for byte against the one-process map. Last, the
# merge's memory at each of $MERGE_RES (default 0.1 and 0.05 m): this build's `rmap merge` of 8
# tiles (block by block for .rmap files) against the whole map's insertion and, with
# RMAP_BASE=<an older build's rmap>, that build's merge of the same tiles (the in-memory merge
# before the streaming one: e.g. a release build of 88d6547). MERGE_ONLY=1 runs that part alone.
set -eu
. "$(dirname "$0")/paths.sh"
R=${RMAP:-$target/release/rmap}
D=$data/lidar
F="$D/kitti_velodyne_000000.bin $D/kitti_velodyne_000001.bin $D/kitti_velodyne_000002.bin"
OUT=$(mktemp -d)
trap 'rm -rf "$OUT"' EXIT
cd "$OUT"
rss() { /usr/bin/time -f "%M KiB %e s" "$@" 2>&1 >/dev/null | tail -1; }
if [ -z "${MERGE_ONLY:-}" ]; then
  echo "whole: $(rss "$R" insert $F --res 0.1 --structure hash --out whole.rmap)"
  echo "one frame: $(rss "$R" insert "$D/kitti_velodyne_000000.bin" --res 0.1 --structure hash --out one.rmap)"
  for i in 0 1 2 3 4 5 6 7; do
    echo "tile $i: $(rss "$R" insert $F --res 0.1 --structure hash --tile $i/8 --out tile-$i.rmap)"
  done
  rm -f tile-*.rmap
  s=$(date +%s.%N)
  "$R" insert $F --res 0.1 --structure hash --out whole.rmap >/dev/null
  e=$(date +%s.%N); echo "one process wall: $(echo "$e - $s" | bc) s"
  s=$(date +%s.%N)
  seq 0 7 | xargs -P 2 -I{} "$R" insert $F --res 0.1 --structure hash --tile {}/8 --out tile-{}.rmap >/dev/null
  e=$(date +%s.%N); echo "8 tiles, 2 at a time, wall: $(echo "$e - $s" | bc) s"
  echo "merge: $(rss "$R" merge tile-?.rmap --out merged.rmap)"
  cmp whole.rmap merged.rmap && echo "merged == whole (cmp)"
  ls -l whole.rmap tile-*.rmap | awk '{print $5, $9}'
fi
rm -f tile-*.rmap merged.rmap one.rmap
for res in ${MERGE_RES:-0.1 0.05}; do
  echo "res $res: insert whole: $(rss "$R" insert $F --res "$res" --structure hash --out w.rmap)"
  seq 0 7 | xargs -P 2 -I{} "$R" insert $F --res "$res" --structure hash --tile {}/8 --out t-{}.rmap >/dev/null
  echo "res $res: merge 8 tiles: $(rss "$R" merge t-?.rmap --out m.rmap)"
  cmp w.rmap m.rmap && echo "res $res: merged == whole (cmp)"
  if [ -n "${RMAP_BASE:-}" ]; then
    echo "res $res: base merge 8 tiles: $(rss "$RMAP_BASE" merge t-?.rmap --out b.rmap)"
    cmp w.rmap b.rmap && echo "res $res: base merged == whole (cmp)"
  fi
  echo "res $res: map file $(wc -c < w.rmap) B, cells $(od -An -tu8 -j $(($(wc -c < w.rmap) - 12)) -N8 w.rmap)"
  rm -f t-?.rmap m.rmap b.rmap
done
