# drq_pref on an NVIDIA GPU, rendering headless with EGL. See docker/README.md for build and run commands.
#   BASE    the base image: any Debian/Ubuntu image with Python >= 3.10. No CUDA image is needed: torch's wheel
#           brings its CUDA runtime, and the NVIDIA container toolkit mounts the host's driver
#   TORCH   what pip installs for torch (default torch==2.13.0)
#   TORCH_INDEX  the wheel index torch comes from: empty = PyPI, whose Linux torch 2.13.0 is a CUDA 13 build
#           (host driver 580 or newer); for an older driver, PyTorch's index of a CUDA it supports, e.g.
#           https://download.pytorch.org/whl/cu128 (driver 570 or newer); .../whl/cpu for no GPU
#   WHEELS  a folder of the build context where pip also looks for torch, e.g. the CUDA torch wheel that fits the
#           host's driver, fetched elsewhere (a CPU torch wheel there builds a CPU-only image). Not .whl/: that is
#           scripts/device_check.sh's folder, which refuses torch-* and numpy-* wheels (they would shadow the GPU
#           machine's own CUDA torch)
#   PIP_CERT  a CA bundle in the build context for pip to trust (behind a TLS-inspecting proxy)
ARG BASE=ubuntu:24.04
FROM ${BASE}
ARG TORCH=torch==2.13.0
ARG TORCH_INDEX=
ARG WHEELS=
ARG PIP_CERT=
ENV DEBIAN_FRONTEND=noninteractive \
    PIP_NO_CACHE_DIR=1 \
    MUJOCO_GL=egl \
    PYOPENGL_PLATFORM=egl \
    NVIDIA_VISIBLE_DEVICES=all \
    NVIDIA_DRIVER_CAPABILITIES=compute,utility,graphics
# glvnd's libEGL dispatches to a vendor: NVIDIA's (libEGL_nvidia.so.0, mounted by the container toolkit when
# `graphics` is among the capabilities) through the vendor file below, else Mesa's software EGL.
RUN apt-get update \
 && apt-get install -y --no-install-recommends python3 python3-venv python3-pip ca-certificates \
      libglvnd0 libegl1 libgl1 libopengl0 libegl-mesa0 libgl1-mesa-dri \
 && rm -rf /var/lib/apt/lists/* \
 && mkdir -p /usr/share/glvnd/egl_vendor.d \
 && printf '{"file_format_version": "1.0.0", "ICD": {"library_path": "libEGL_nvidia.so.0"}}\n' \
      > /usr/share/glvnd/egl_vendor.d/10_nvidia.json
WORKDIR /opt/drq_pref
COPY . .
# torch first (from TORCH_INDEX, PyPI, or a wheel in WHEELS), then the README's setup command, without the
# browser: setup's `torch==2.13.0` is then already met, so the CUDA build stays
RUN if [ -n "$PIP_CERT" ]; then export PIP_CERT="$PWD/$PIP_CERT"; else unset PIP_CERT; fi \
 && python3 -m venv .venv \
 && .venv/bin/pip install ${WHEELS:+--find-links "$WHEELS"} \
      ${TORCH_INDEX:+--index-url "$TORCH_INDEX" --extra-index-url https://pypi.org/simple} "$TORCH" \
 && SETUP_BROWSER=0 scripts/setup.sh \
 && rm -rf .whl
ENV PATH=/opt/drq_pref/.venv/bin:$PATH
WORKDIR /runs
ENTRYPOINT ["drq-pref-train"]
CMD ["task=walker_walk", "method=policer", "run_dir=/runs/walker_walk/policer/seed_1"]
