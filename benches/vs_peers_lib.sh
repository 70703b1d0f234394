# Sourced by benches/vs_peers.sh and benches/vs_peers_seq.sh (bash, after paths.sh and
# timing.sh): one run of each tool as a CSV row, checked, and the medians and ratios against
# Bonxai.
#
# A row: tool,structure,threads,wall_s,peak_rss_kib,insert_s,occupied,free,scans,points.
# Every function exits the script (status 1, one line on stderr) when a tool fails or prints
# anything but the line it should.

peers_die() { echo "vs_peers: $*" >&2; exit 1; }

# `timed OUT CMD...`: CMD's stdout into OUT; its wall seconds and peak RSS (KiB) into $work/time
# (`timed_run`, benches/timing.sh).
#
# With WARMUP=1 (the default) CMD first runs once untimed. A fresh process's page faults cost
# what ran before it: the VMs this project measures on hand memory the guest has freed back to
# the host after about two seconds (virtio-balloon free page reporting), and touching it again
# costs a host fault. rmap's one-thread KITTI insertion took 0.125 s right after OctoMap or a
# 2 s CPU spin and 0.100 s right after another rmap run (medians of 6 to 8 rounds); in the
# rounds below Bonxai always followed an rmap run and rmap's first row OctoMap. Each tool now
# runs right after itself, as in a batch script. OctoMap (`timed_cold`) takes no warm-up run:
# its seconds make the state it starts in a small part of its time.
timed() {
  if [ "${WARMUP:-1}" = 1 ]; then
    "${@:2}" >/dev/null 2>&1 || true
  fi
  timed_cold "$@"
}

# `timed_cold OUT CMD...`: `timed` without the warm-up run.
timed_cold() {
  timed_run "$@" || peers_die "failed (exit $?): ${*:2}"
}

# `json_fields FILE KEY...`: the numeric values of KEYs in FILE, one JSON object on one line.
json_fields() {
  local file=$1
  shift
  awk -v keys="$*" -v file="$file" '
    { line = $0 }
    END {
      if (NR != 1 || line !~ /^\{.*\}$/) { print file ": not one JSON object on one line" > "/dev/stderr"; exit 1 }
      n = split(keys, k, " ")
      for (i = 1; i <= n; i++) {
        if (!match(line, "\"" k[i] "\": *-?[0-9]+(\\.[0-9]+)?([eE][-+]?[0-9]+)?[,}]")) {
          print file ": no number \"" k[i] "\" in: " line > "/dev/stderr"; exit 1
        }
        v = substr(line, RSTART, RLENGTH); sub(/^[^:]*: */, "", v); sub(/[,}]$/, "", v)
        printf "%s%s", (i > 1 ? " " : ""), v
      }
      print ""
    }' "$file"
}

# `word_fields FILE KEY...`: the values after KEYs in FILE's one line of `key value` pairs
# (the octomap_insert example's output).
word_fields() {
  local file=$1
  shift
  awk -v keys="$*" -v file="$file" '
    { line = $0; for (i = 1; i < NF; i++) v[$i] = $(i + 1) }
    END {
      if (NR != 1) { print file ": not one line" > "/dev/stderr"; exit 1 }
      n = split(keys, k, " ")
      for (i = 1; i <= n; i++) {
        if (!(k[i] in v) || v[k[i]] !~ /^-?[0-9]+(\.[0-9]+)?([eE][-+]?[0-9]+)?$/) {
          print file ": no number after \"" k[i] "\" in: " line > "/dev/stderr"; exit 1
        }
        printf "%s%s", (i > 1 ? " " : ""), v[k[i]]
      }
      print ""
    }' "$file"
}

# `bonxai_row ROWS CMD...`: run a Bonxai driver (one JSON line out), append its row to ROWS.
bonxai_row() {
  local rows=$1 wall rss vals ins occ fre pts scans
  shift
  timed "$work/out" "$@"
  read -r wall rss <"$work/time"
  vals=$(json_fields "$work/out" insert_s occupied free points memory_bytes) ||
    peers_die "malformed output of $1"
  read -r ins occ fre pts _ <<<"$vals"
  # The one-frame driver prints no "scans": it inserts one.
  scans=$(json_fields "$work/out" scans 2>/dev/null) || scans=1
  echo "bonxai,bonxai,1,$wall,$rss,$ins,$occ,$fre,$scans,$pts" | tee -a "$rows"
}

# `octomap_row ROWS INPUT RES`: the octomap_insert example on INPUT (a file or a scan folder).
octomap_row() {
  local rows=$1 wall rss vals ins occ fre pts scans
  timed_cold "$work/out" "$target/release/examples/octomap_insert" "$2" "$3"
  read -r wall rss <"$work/time"
  vals=$(word_fields "$work/out" insert_s occupied free points scans) ||
    peers_die "malformed output of octomap_insert"
  read -r ins occ fre pts scans <<<"$vals"
  echo "octomap,octomap,1,$wall,$rss,$ins,$occ,$fre,$scans,$pts" | tee -a "$rows"
}

# `rmap_row ROWS STRUCTURE THREADS RES FLAGS INPUT...`: `rmap insert --octomap-arith`
# (OctoMap's cells exactly) with the insert flags in FLAGS (a word list, may be empty; the
# row's structure is then named STRUCTURE+FLAGS), its metrics row checked.
rmap_row() {
  local rows=$1 s=$2 t=$3 res=$4 flags=$5 tag wall rss
  shift 5
  tag=${flags//--/}
  tag=${tag// /}
  # The metrics row on stdout, as `rmap insert` prints it by default: `--metrics FILE` would
  # add an fsync and a rename (its atomic write) to the whole process's wall.
  # shellcheck disable=SC2086 # FLAGS is a list of flags
  timed "$work/out" "$target/release/rmap" insert "$@" --res "$res" --structure "$s" \
    --threads "$t" --octomap-arith $flags
  read -r wall rss <"$work/time"
  # structure,resolution,scans,points,cells,occupied,free,insert_seconds,memory_bytes
  tail -n 1 "$work/out" | awk -F, -v s="$s" -v n="$s${tag:++$tag}" -v t="$t" -v w="$wall" -v m="$rss" '
    NF != 9 || $1 != s { bad = 1 }
    { for (c = 2; c <= 9; c++) if ($c !~ /^[0-9]+(\.[0-9]+)?([eE][-+]?[0-9]+)?$/) bad = 1 }
    bad { print "vs_peers: malformed rmap metrics row: " $0 > "/dev/stderr"; exit 1 }
    { printf "rmap,%s,%s,%s,%s,%s,%s,%s,%s,%s\n", n, t, w, m, $8, $6, $7, $3, $4 }' \
    >"$work/row" || exit 1
  tee -a "$rows" <"$work/row"
}

# `same_input ROWS`: every tool read the same scans and points (else the ratios compare
# different work).
same_input() {
  awk -F, '{ k = $9 " scans, " $10 " points"; if (NR > 1 && k != first) { bad = $1 "/" $2 ": " k; exit 1 } first = k }
    END { if (bad != "") { print "vs_peers: not the same input: " bad ", the first row " first > "/dev/stderr"; exit 1 } }' "$1"
}

# `summarize ROWS`: per configuration the medians of wall, insertion and peak RSS, the cell
# counts, and the ratios against Bonxai's medians (insertion speed; rmap's whole process
# against Bonxai's insertion alone; peak RSS). Then how Bonxai's free cells differ.
summarize() {
  same_input "$1" || exit 1
  echo "configuration,median_wall_s,median_insert_s,median_peak_rss_mib,occupied,free,insert_speed_vs_bonxai,wall_vs_bonxai_insert,rss_vs_bonxai"
  awk -F, '
    function median(key, col,   i, j, n, v, tmp) {
      n = count[key]
      for (i = 1; i <= n; i++) v[i] = val[key, col, i]
      for (i = 1; i <= n; i++) for (j = i + 1; j <= n; j++) if (v[j] < v[i]) { tmp = v[i]; v[i] = v[j]; v[j] = tmp }
      return v[int((n + 1) / 2)]
    }
    { k = $1 "/" $2 "/" $3 "t"; count[k]++; for (c = 4; c <= 6; c++) val[k, c, count[k]] = $c; occ[k] = $7; free[k] = $8 }
    END {
      b = "bonxai/bonxai/1t"; bi = median(b, 6); bm = median(b, 5)
      for (k in count) {
        w = median(k, 4); m = median(k, 5); ins = median(k, 6)
        printf "%s,%.3f,%.3f,%.1f,%s,%s,%.2f,%.2f,%.2f\n", k, w, ins, m / 1024, occ[k], free[k], bi / ins, bi / w, m / bm
      }
    }' "$1" | sort
  awk -F, '$1 == "bonxai" { bo = $7; bf = $8 } $1 == "rmap" && $2 !~ /[+]/ { ro = $7; rf = $8 }
    $1 == "rmap" && $2 ~ /[+]discretize/ { dof = $7 " occupied, " $8 " free" }
    END {
      if (bf != "" && rf > 0) d = 100 * (rf - bf) / rf
      if (bf != "" && rf > 0) printf "# bonxai: %d occupied, %d free; rmap (OctoMap'"'"'s cells): %d occupied, %d free; bonxai marks %.1f %% %s free cells\n", bo, bf, ro, rf, (d < 0 ? -d : d), (d < 0 ? "more" : "fewer")
      if (dof != "") print "# rmap --discretize (OctoMap'"'"'s discretized cells): " dof
    }' "$1"
}
