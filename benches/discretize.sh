#!/usr/bin/env bash
# bash benches/discretize.sh INPUT RES [ROUNDS] [rmap insert flags...]  (after cargo build --release --bin rmap -p rmap-octomap --example octomap_insert)
# Plain against discretized insertion, rmap (hash, 1 thread, --octomap-arith) and OctoMap,
# alternating, one process per run; prints median insert seconds and cell counts.
set -euo pipefail
cd "$(dirname "$0")/.."
echo "tool,mode,median_insert_s,occupied,free"
input=$1; res=$2; rounds=${3:-3}; shift 3 || true; extra=("$@")
rows=$(mktemp); m=$(mktemp)
for _ in $(seq "$rounds"); do
  for d in "" --discretize; do
    target/release/examples/octomap_insert "$input" "$res" $d | awk -v d="${d:-plain}" '{ for (i = 1; i < NF; i++) v[$i] = $(i + 1); print "octomap," d "," v["insert_s"] "," v["occupied"] "," v["free"] }' >> "$rows"
    rm -f "$m"; target/release/rmap insert "$input" --res "$res" --structure hash --threads 1 --octomap-arith --metrics "$m" "${extra[@]}" $d
    tail -n 1 "$m" | awk -F, -v d="${d:-plain}" '{ print "rmap," d "," $8 "," $6 "," $7 }' >> "$rows"
  done
done
sort -t, -k1,2 -k3,3g "$rows" | awk -F, '{ k = $1 "," $2; n[k]++; v[k, n[k]] = $3; o[k] = $4; f[k] = $5 }
  END { for (k in n) printf "%s,%.3f,%s,%s\n", k, v[k, int((n[k] + 1) / 2)], o[k], f[k] }' | sort
rm -f "$rows" "$m"
