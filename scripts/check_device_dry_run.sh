#!/usr/bin/env bash
# The CPU dry run of scripts/device_check.sh, in two calls, under 2 minutes:
#   1. the whole check at tiny scale (DEVICE=cpu NO_WHEELS=1; walker_walk at 32 pixels with small networks, 2000
#      frames of which 1000 are seed frames, so updates run and PoLiCER has its feedback session; the bench and
#      resume steps at their tiny scale): every step must pass, the summary must give frames/s with the seed
#      frames and over the steady rows, and each step's seconds are printed (the times docs/cluster.md gives);
#   2. the same check stopped by SIGTERM to its process group a second into its preflight (about 3 s after its
#      start), as a lent machine's limit would stop it: OUT must hold a summary from before the preflight, and
#      after the TERM summary.md and device_check.tar.gz, the summary saying it was written on the TERM, the
#      preflight "stopped" and the rest "not reached".
# Each time no process of the check may be left behind. Exit 0 when all of that holds, else one line saying what
# does not and exit 1.
#
#   scripts/check_device_dry_run.sh [OUT_DIR]     # default: a fresh directory under /tmp; the calls' OUT_DIR/full, OUT_DIR/killed
set -uo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
fail() { echo "check_device_dry_run: FAIL: $*"; exit 1; }
[ $# -le 1 ] || { echo "check_device_dry_run: error: usage: scripts/check_device_dry_run.sh [OUT_DIR]" >&2; exit 2; }
base=${1:-$(mktemp -d /tmp/device_dry_run.XXXXXX)}
mkdir -p "$base/full" "$base/killed" || { echo "check_device_dry_run: error: cannot make $base" >&2; exit 2; }
rm -f "$base"/*/summary.md "$base"/*/device_check.tar.gz  # a stale pair must not pass for this run's
py=${PYTHON:-$root/.venv/bin/python}
[ -x "$py" ] || py=python3
tiny="image_size=32 num_filters=8 reward.num_filters=8 feature_dim=16 hidden_dim=32 reward.hidden_dim=16"
tiny+=" num_seed_frames=1000 num_eval_episodes=1 render_quality=fast reward.epochs=2 reward.ensemble_size=2"
tiny+=" replay_buffer_size=10000 num_threads=1"

no_orphan() {  # nothing may still run with the check's working directory in its command line
    local out=$1 work
    work=$(tar -xzOf "$out/device_check.tar.gz" ./settings.tsv 2>/dev/null | sed -n 's/^work\t//p')
    [ -n "$work" ] || fail "$out/device_check.tar.gz's settings.tsv does not name the working directory"
    sleep 1
    for proc in /proc/[0-9]*; do
        [ "${proc#/proc/}" = $$ ] && continue
        cmd=$(tr '\0' ' ' < "$proc/cmdline" 2>/dev/null) || continue
        case $cmd in *"$work"*) fail "a process of the check is still running: ${proc#/proc/} $cmd" ;; esac
    done
    case $work in */device_check.??????) rm -rf -- "$work" ;; esac  # the runs' own files: OUT has the rest
}
whole_pair() {  # OUT's two files, the archive readable and holding the summary, the steps and the log
    local out=$1 listing
    [ -s "$out/summary.md" ] || fail "no $out/summary.md"
    [ -s "$out/device_check.tar.gz" ] || fail "no $out/device_check.tar.gz"
    listing=$(tar -tzf "$out/device_check.tar.gz" 2>/dev/null) || fail "$out/device_check.tar.gz is not readable"
    for member in ./summary.md ./device_check.log ./settings.tsv; do
        grep -qx -- "$member" <<<"$listing" || fail "the archive lacks $member"
    done
}

begin=$SECONDS
DEVICE=cpu NO_WHEELS=1 FRAMES=2000 BATCH=32 EXTRA="$tiny" PYTHON=$py \
    timeout -s TERM -k 30 110 "$root/scripts/device_check.sh" "$base/full" > "$base/full.log" 2>&1
rc=$?
took=$((SECONDS - begin))
echo "check_device_dry_run: the whole check exited $rc after $took s"
summary=$base/full/summary.md
whole_pair "$base/full"
for name in preflight egl renderer e2e bench resume; do
    grep -q "^| $name | " "$summary" || fail "the summary does not list step $name"
done
[ "$rc" = 0 ] || fail "the whole check failed (exit $rc; $summary says which step, $base/full.log why)"
grep -q '^| drqv2 | 2000 | ' "$summary" && grep -q '^| policer | 2000 | ' "$summary" \
    || fail "the summary has no finished end-to-end row for both methods"
grep -q 'frames 1000–2000' "$summary" || fail "the summary gives no steady rate over frames 1000–2000"
grep -q 'Exact resume on .*: True' "$summary" || fail "the summary does not report an exact resume"
no_orphan "$base/full"

begin=$SECONDS  # a session of its own, as the device tool's limit stops it: TERM to the whole group
DEVICE=cpu NO_WHEELS=1 FRAMES=2000 BATCH=32 EXTRA="$tiny" PYTHON=$py \
    setsid "$root/scripts/device_check.sh" "$base/killed" > "$base/killed.log" 2>&1 &
pid=$!
for _ in $(seq 300); do grep -q '^== preflight' "$base/killed.log" 2>/dev/null && break; sleep 0.1; done
grep -q '^Written as the check began, before the preflight' "$base/killed/summary.md" 2>/dev/null \
    || fail "OUT holds no summary as the preflight begins"
sleep 1  # into the preflight (its imports take a few seconds here, its installs more there)
kill -TERM -- "-$pid"
wait "$pid"
rc=$?
echo "check_device_dry_run: the check stopped during its preflight exited $rc after $((SECONDS - begin)) s"
[ "$rc" = 143 ] || fail "the check did not end on the TERM (exit $rc)"
whole_pair "$base/killed"
grep -q '^Written stopped by SIGTERM' "$base/killed/summary.md" || fail "the summary does not say it was written on the TERM"
grep -q '^| preflight | stopped by a signal' "$base/killed/summary.md" || fail "the preflight is not the step stopped"
grep -q '^| e2e | not reached' "$base/killed/summary.md" || fail "the steps after the preflight are not 'not reached'"
no_orphan "$base/killed"

echo "check_device_dry_run: OK in $((SECONDS)) s: $summary; the steps of the whole check:"
awk '/^\| step \|/ {on = 1} on && !/^\|/ {exit} on' "$summary"
awk '/^\| method \|/ {on = 1} on && !/^\|/ {exit} on' "$summary"
