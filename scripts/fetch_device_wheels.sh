#!/usr/bin/env bash
# Wheels that scripts/device_check.sh installs on a GPU machine with no network (issue 4, item 4).
# The GPU image has Python 3.12 with torch, numpy, scipy, absl, lxml, protobuf, tqdm, imageio and tensorboard;
# this adds the simulator, dm_control and Hydra. dm_control's wheel is slimmed to the suite (the locomotion
# soccer/walker assets and the dog assets are 45 MB the wall-clock check never loads), so that everything
# travels in well under 64 MB.
#   scripts/fetch_device_wheels.sh [DIR]      # default DIR: .whl (git-ignored)
set -euo pipefail
dir=${1:-.whl}
mkdir -p "$dir"
py=${PYTHON:-python3}
platform=(--platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_24_x86_64
          --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64)
"$py" -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp "${platform[@]}" \
    -d "$dir" mujoco==3.3.0 dm-control==1.0.28 dm-env==2.0 dm-tree==0.1.10 glfw==2.11.1 pyopengl==3.1.10 \
    hydra-core==1.3.8 omegaconf==2.3.1
# antlr4 4.9.3 (omegaconf's parser runtime) ships as an sdist only: build its pure-Python wheel here.
ls "$dir"/antlr4_python3_runtime-4.9.3-*.whl >/dev/null 2>&1 ||
    "$py" -m pip wheel -q --no-deps -w "$dir" antlr4-python3-runtime==4.9.3
"$py" - "$dir" <<'PY'
import pathlib, sys, zipfile
wheel = next(pathlib.Path(sys.argv[1]).glob("dm_control-1.0.28-*.whl"))
drop = ("dm_control/locomotion/", "dm_control/suite/dog_assets/", "dm_control/mujoco/testing/",
        "dm_control/blender/", "dm_control/mjcf/test_assets/")
slim = wheel.with_name(wheel.name + ".slim")
with zipfile.ZipFile(wheel) as src, zipfile.ZipFile(slim, "w", zipfile.ZIP_DEFLATED) as dst:
    for item in src.infolist():
        if not item.filename.startswith(drop):
            dst.writestr(item, src.read(item.filename))
slim.replace(wheel)
PY
du -sh "$dir"
