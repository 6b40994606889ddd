#!/usr/bin/env bash
# The GPU check of issue 4 (item 4): on one GPU with no network, in under 8 minutes, time drqv2 and policer
# on walker_walk with EGL rendering on the GPU, and project their full 1M-frame budgets.
#
#   scripts/fetch_device_wheels.sh            # here, with network: the wheels it needs, into .whl/
#   scripts/device_check.sh OUT_DIR           # there: OUT_DIR gets wallclock.md/.csv, timing CSVs and the log
#
# Settings through the environment: FRAMES (frames per short run, default 20000), DEVICE (default cuda),
# PYTHON (default python3), WHEELS (default .whl beside this repo), RUNS (scratch run dirs, default /tmp),
# EXTRA (more Hydra overrides for both runs, e.g. "render_quality=fast" for a dry run on a CPU).
set -uo pipefail
out=${1:?usage: scripts/device_check.sh OUT_DIR}
root=$(cd "$(dirname "$0")/.." && pwd)
frames=${FRAMES:-20000}
device=${DEVICE:-cuda}
py=${PYTHON:-python3}
wheels=${WHEELS:-$root/.whl}
runs=${RUNS:-/tmp/drq_pref_device_runs}
mkdir -p "$out" || exit 1
exec > >(tee "$out/device_check.log") 2>&1
start=$(date +%s)

if ls "$root"/.gl/*.deb >/dev/null 2>&1; then  # GL loader libraries carried as Debian packages
    for f in "$root"/.gl/*.deb; do dpkg -x "$f" /; done
    ldconfig
fi
vendor=/usr/local/nvidia/share/glvnd/egl_vendor.d/10_nvidia.json
[ -f "$vendor" ] && export __EGL_VENDOR_LIBRARY_FILENAMES=$vendor
if ls "$wheels"/*.whl >/dev/null 2>&1; then
    "$py" -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/drq_pref_site \
        "$wheels"/*.whl || { echo "device_check: error: could not install the wheels in $wheels"; exit 1; }
    export PYTHONPATH=/tmp/drq_pref_site
fi
export PYTHONPATH=$root${PYTHONPATH:+:$PYTHONPATH} MUJOCO_GL=egl PYTHONUNBUFFERED=1

command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv \
    | tee "$out/gpu.csv"
"$py" - <<'PY' || { echo "device_check: error: the Python environment is incomplete (see above)"; exit 1; }
import torch, mujoco, dm_control, hydra, drq_pref
from drq_pref.envs import make_env
print("torch", torch.__version__, "cuda", torch.cuda.is_available() and torch.cuda.get_device_name(),
      "mujoco", mujoco.__version__)
make_env("walker_walk", seed=1).reset()  # EGL starts here, or fails in one line
print("EGL rendering works")
PY

rm -rf "$runs"
# 7 minutes for both runs, whatever FRAMES says: a run cut off leaves no table, so keep FRAMES modest.
timeout 420 "$py" -m drq_pref.cli.wallclock --frames "$frames" --tasks walker_walk --methods drqv2 policer \
    --out "$runs" -- precision=bf16 "device=$device" ${EXTRA:-}
status=$?
cp "$runs"/wallclock.md "$runs"/wallclock.csv "$out"/ 2>/dev/null
for method in drqv2 policer; do
    for log in timing feedback eval; do
        cp "$runs/walker_walk/$method/$log.csv" "$out/${method}_$log.csv" 2>/dev/null
    done
done
rm -f "$out/drqv2_feedback.csv"
echo "device_check: finished with status $status in $(( $(date +%s) - start )) s"
exit $status
