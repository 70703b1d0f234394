#!/usr/bin/env bash
# Time per scan over a simulated drive, rmap (hash, octree) against OctoMap, and the peak
# memory of streaming insertion against the map's own size.
#
#   bash benches/per_scan.sh [SCANS] [RES] [OUT]
#
# SCANS defaults to 100, RES to 0.1, OUT to $CARGO_TARGET_DIR/per_scan (target/per_scan).
# `rmap simulate` writes the drive as a 3DTK folder: by default (SIM) a long straight street
# (24×1 blocks), one scan every 6 m, 32 beams to 60 m, so that every scan sees about the same
# work (ray cells per 10-scan block within 10 % of each other) and the per-scan trend shows
# the map's growth alone. SIM="--size block --spacing 6" is the city block (3×2 blocks) that
# earlier runs used, whose later scans walk up to 1.46× the first ones' ray cells. Every tool
# inserts every scan from its own sensor origin, rmap with OctoMap's
# ray arithmetic (--octomap-arith) so that both mark the same cells, on all cores (rmap's
# default; OctoMap has one thread). Each writes one CSV row per scan (rmap insert
# --metrics-per-scan; the octomap_insert example's flag of the same name), and
# `rmap compare --per-scan` draws them as OUT/plot/plots/per_scan.svg.
#
# Prints per tool: the peak RSS of the process and the final map's bytes, the mean seconds
# per scan of the first and last 10 scans, the largest 10-scan mean over the first one in
# wall and in CPU seconds (the per-scan CSV's cpu_seconds: all threads; a busy machine moves
# it less than the wall time), and the least and median per-scan wall-time ratio
# OctoMap / rmap. Then the streaming check: peak
# RSS less map bytes after 25, 50 and all scans (flat when memory is the map plus one scan).
# PEER=0 leaves OctoMap out (it takes ~20-40× rmap's time: minutes per 10 scans on a busy
# machine). Needs liboctomap-dev (unless PEER=0) and /usr/bin/time.
set -euo pipefail
. "$(dirname "$0")/paths.sh"
scans=${1:-100}
res=${2:-0.1}
out=${3:-$target/per_scan}
sim=${SIM:---blocks 24,1 --spacing 6}
peer=${PEER:-1}

cargo build --release -q --manifest-path "$root/Cargo.toml" --bin rmap
cargo build --release -q --manifest-path "$root/Cargo.toml" -p rmap-octomap --example octomap_insert
rmap=$target/release/rmap
mkdir -p "$out"
rm -rf "$out/drive"
# shellcheck disable=SC2086 # SIM is a list of flags
"$rmap" simulate --out "$out/drive" --max-scans "$scans" $sim > /dev/null

rss() { awk '/Maximum resident set size/ { print $NF }' "$1"; }
echo "tool,peak_rss_kib,map_bytes,scans"
tools="hash octree"
if [ "$peer" != 0 ]; then
  tools="octomap hash octree"
  "/usr/bin/time" -v -o "$out/octomap.time" "$target/release/examples/octomap_insert" \
    "$out/drive" "$res" --metrics-per-scan "$out/octomap.csv" > /dev/null
  echo "octomap,$(rss "$out/octomap.time"),$(tail -n 1 "$out/octomap.csv" | cut -d, -f7),$(($(wc -l < "$out/octomap.csv") - 1))"
fi
for s in hash octree; do
  "/usr/bin/time" -v -o "$out/$s.time" "$rmap" insert "$out/drive" --res "$res" --structure "$s" \
    --octomap-arith --metrics-per-scan "$out/$s.csv" --quiet > /dev/null
  echo "$s,$(rss "$out/$s.time"),$(tail -n 1 "$out/$s.csv" | cut -d, -f7),$(($(wc -l < "$out/$s.csv") - 1))"
done

echo
echo "tool,first10_s_per_scan,last10_s_per_scan,max_10scan_mean_vs_first,first10_cpu_s_per_scan,max_10scan_cpu_vs_first,min_octomap_ratio,median_octomap_ratio"
# No peer: no OctoMap ratio ("-"); the tool's own file stands in the paste so the columns line up.
for s in $tools; do
  peer_csv="$out/octomap.csv"
  [ "$peer" != 0 ] || peer_csv="$out/$s.csv"
  # Columns: scan,points,seconds,cells,occupied,free,bytes,cpu_seconds (the peer's from $9).
  paste -d, "$out/$s.csv" "$peer_csv" | awk -F, -v tool="$s" -v peer="$peer" '
    NR > 1 { t[NR - 2] = $3; c[NR - 2] = $8; o[NR - 2] = $11; n = NR - 1 }
    # The largest mean of w consecutive values of v (blocks from the first) over the first one.
    function worst_block(v, w,   i, j, m, first, worst) {
      for (i = 0; i < w; i++) first += v[i]
      for (i = 0; i + w <= n; i += w) { m = 0; for (j = i; j < i + w; j++) m += v[j]; if (m / first > worst) worst = m / first }
      return worst
    }
    END {
      for (i = 0; i < n; i++) r[i] = o[i] / t[i]
      # sort the ratios (insertion sort: n is small)
      for (i = 1; i < n; i++) { v = r[i]; j = i - 1; while (j >= 0 && r[j] > v) { r[j + 1] = r[j]; j-- } r[j + 1] = v }
      w = (n < 10) ? n : 10
      for (i = 0; i < w; i++) { first += t[i]; last += t[n - 1 - i]; cfirst += c[i] }
      first /= w; last /= w; cfirst /= w
      worst = worst_block(t, w); cworst = worst_block(c, w)
      if (peer == 0 || tool == "octomap") printf "%s,%.4f,%.4f,%.2f,%.4f,%.2f,-,-\n", tool, first, last, worst, cfirst, cworst
      else printf "%s,%.4f,%.4f,%.2f,%.4f,%.2f,%.1f,%.1f\n", tool, first, last, worst, cfirst, cworst, r[0], r[int(n / 2)]
    }'
done

echo
echo "structure,scans,peak_rss_kib,map_kib,rss_less_map_kib"
for s in hash octree; do
  for k in $((scans / 4)) $((scans / 2)) "$scans"; do
    "/usr/bin/time" -v -o "$out/stream.time" "$rmap" insert "$out/drive" --scan-range "0..$k" \
      --res "$res" --structure "$s" --octomap-arith --metrics-per-scan "$out/stream.csv" --quiet > /dev/null
    peak=$(rss "$out/stream.time")
    map=$(($(tail -n 1 "$out/stream.csv" | cut -d, -f7) / 1024))
    echo "$s,$k,$peak,$map,$((peak - map))"
  done
done

plotted="$out/hash.csv,$out/octree.csv"
if [ "$peer" != 0 ]; then plotted="$plotted,$out/octomap.csv"; fi
"$rmap" compare --per-scan "$plotted" --out "$out/plot" --quiet
echo
echo "plot: $out/plot/plots/per_scan.svg"
