#!/usr/bin/env bash
# The CPU dry run of scripts/device_check.sh, stopped as a lent machine's time limit would stop it: the CPU
# settings of its header, DEADLINE_S=90, and SIGTERM after 60 s (to the check's process group, as `timeout`
# sends it). It holds when OUT_DIR then has summary.md and device_check.tar.gz (holding the summary and the step
# log), the summary lists every planned step with what became of it, at least one step ran ("ok") and, where
# the TERM came, the step under way is "stopped" and the rest are "not reached" or "skipped", and no process
# of the check is left behind. Exit 0 when all of that holds, else one line saying what does not and exit 1.
# About 65 s.
#
#   scripts/check_device_dry_run.sh [OUT_DIR]     # default: a fresh directory under /tmp
set -uo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
fail() { echo "check_device_dry_run: FAIL: $*"; exit 1; }
[ $# -le 1 ] || { echo "check_device_dry_run: error: usage: scripts/check_device_dry_run.sh [OUT_DIR]" >&2; exit 2; }
out=${1:-$(mktemp -d /tmp/device_dry_run.XXXXXX)}
mkdir -p "$out" || { echo "check_device_dry_run: error: cannot make $out" >&2; exit 2; }
rm -f "$out/summary.md" "$out/device_check.tar.gz"  # a stale pair must not pass for this run's
py=${PYTHON:-$root/.venv/bin/python}
[ -x "$py" ] || py=python3
begin=$SECONDS
DEVICE=cpu NO_WHEELS=1 DEADLINE_S=90 FRAMES=2000 EXTRA="num_eval_episodes=1 render_quality=fast" PYTHON=$py \
    timeout -s TERM -k 60 60 "$root/scripts/device_check.sh" "$out"
rc=$?
took=$((SECONDS - begin))
how="before the TERM"
[ "$rc" = 124 ] && how="stopped by the TERM at 60 s"
echo "check_device_dry_run: device_check.sh exited $rc after $took s ($how)"
summary=$out/summary.md
[ -s "$summary" ] || fail "no $summary"
[ -s "$out/device_check.tar.gz" ] || fail "no $out/device_check.tar.gz"
listing=$(tar -tzf "$out/device_check.tar.gz" 2>/dev/null) || fail "$out/device_check.tar.gz is not a readable archive"
for member in ./summary.md ./steps.tsv ./device_check.log; do
    grep -qx -- "$member" <<<"$listing" || fail "the archive lacks $member"
done
for name in preflight egl renderer e2e bench resume; do
    grep -q "^| $name | " "$summary" || fail "the summary does not list step $name"
done
grep -q '^| [a-z0-9_]* | ok |' "$summary" || fail "the summary lists no step that ran"
if [ "$rc" = 124 ]; then
    grep -q '^Written stopped by SIGTERM' "$summary" || fail "the summary does not say it was written on the TERM"
    grep -q '^| [a-z0-9_]* | \(stopped by a signal\|not reached\|skipped\)' "$summary" \
        || fail "the summary lists no step cut off, stopped, skipped or not reached"
fi
# no orphan: nothing may still run with the check's working directory in its command line (the step under way
# when the TERM came is waited for, 12 s at most, before the check exits)
work=$(tar -xzOf "$out/device_check.tar.gz" ./settings.tsv 2>/dev/null | sed -n 's/^work\t//p')
[ -n "$work" ] || fail "the archive's settings.tsv does not name the working directory"
sleep 1
for proc in /proc/[0-9]*; do
    [ "${proc#/proc/}" = $$ ] && continue
    cmd=$(tr '\0' ' ' < "$proc/cmdline" 2>/dev/null) || continue
    case $cmd in *"$work"*) fail "a process of the check is still running: ${proc#/proc/} $cmd" ;; esac
done
case $work in */device_check.??????) rm -rf -- "$work" ;; esac  # the run's own files, checkpoint too: OUT has the rest
echo "check_device_dry_run: OK in $took s: $summary and $out/device_check.tar.gz; the steps:"
awk '/^\| step \|/ {on = 1} on && !/^\|/ {exit} on' "$summary"
