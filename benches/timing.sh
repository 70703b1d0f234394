# Sourced by the bash benches (after paths.sh, with $work set): `timed_run OUT CMD...` runs
# CMD with its stdout into OUT and writes its wall seconds and peak RSS (KiB) into $work/time;
# it returns CMD's status (and writes nothing) when CMD fails.
#
# The wall is bash's microsecond clock around the whole run (time(1)'s own %e has 10 ms steps,
# 5 % of a 0.2 s run and an eighth of a 0.08 s one); it includes time(1)'s fork and exec, so it
# errs against the tool.
timed_run() {
  local out=$1 t0 t1 rss
  shift
  t0=$EPOCHREALTIME
  /usr/bin/time -f "%M" -o "$work/rss" "$@" >"$out" || return
  t1=$EPOCHREALTIME
  read -r rss <"$work/rss"
  awk -v a="$t0" -v b="$t1" -v m="$rss" 'BEGIN { printf "%.6f %s\n", b - a, m }' >"$work/time"
}
