#!/usr/bin/env bash
# What scripts/device_check.sh needs on a GPU machine with no network, fetched here: wheels into .whl/ and the
# GL loader libraries as Debian packages into .gl/ (both git-ignored; name both in the device tool's `carry`;
# device_check.sh stops in one line without them, unless NO_WHEELS).
# The GPU image has Python 3.12 with torch, numpy, scipy, absl, lxml, protobuf, tqdm, imageio, cloudpickle and
# tensorboard; this adds the simulator, dm_control, Meta-World (for window_open) and Hydra. dm_control's wheel
# is slimmed to the suite (the locomotion soccer/walker assets and the dog assets are 45 MB no check loads), so
# that everything travels in under the tool's 64 MB.
#   scripts/fetch_device_wheels.sh [DIR]      # default DIR: .whl
set -euo pipefail
dir=${1:-.whl}
mkdir -p "$dir"
py=${PYTHON:-python3}
platform=(--platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_24_x86_64
          --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64)
"$py" -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp "${platform[@]}" \
    -d "$dir" mujoco==3.3.0 dm-control==1.0.28 dm-env==2.0 dm-tree==0.1.10 glfw==2.11.1 pyopengl==3.1.10 \
    hydra-core==1.3.8 omegaconf==2.3.1 metaworld==3.1.1 gymnasium==1.4.0 farama-notifications==0.0.6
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
# libEGL and its dispatch (glvnd), which the image lacks; the NVIDIA driver's own EGL library is mounted there
gl=$(dirname "$dir")/.gl
mkdir -p "$gl" /tmp/amd64/partial
apt=(-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 -oDir::State::Lists=/tmp/amd64)
apt-get "${apt[@]}" update -qq
(cd "$gl" && apt-get "${apt[@]}" download -qq libegl1 libglvnd0 libopengl0 libgl1 libglx0)
# device_check.sh refuses a torch or numpy wheel here (installed first on the path, it would shadow the GPU
# image's own CUDA torch and the numpy that torch was built against): say so now, where it can be fixed
for f in "$dir"/torch-*.whl "$dir"/numpy-*.whl; do
    [ -e "$f" ] && { echo "fetch_device_wheels: error: $f would shadow the GPU machine's own torch / numpy, and device_check.sh refuses it: delete it" >&2; exit 1; }
done
du -sh "$dir" "$gl"
