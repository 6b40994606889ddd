"""What a run or a figure was measured on, and what that hardware does natively."""
from __future__ import annotations

import platform
import sys
from pathlib import Path
from typing import Any

# x86 flags under which oneDNN runs bf16 matrix maths natively; without them autocast emulates bf16 and an
# agent update is about 10x slower than in fp32 (AVX2-only AMD EPYC, docs/results/README.md)
BF16_CPU_FLAGS = ("amx_bf16", "avx512_bf16")
PRECISIONS = ("auto", "fp32", "bf16")
_warned: set[str] = set()


def warn_once(text: str) -> None:
    """One stderr line per process, however many parts (agent, reward model, config check) find the same."""
    if text not in _warned:
        _warned.add(text)
        print(f"drq-pref: warning: {text}", file=sys.stderr)


def _cpuinfo(field: str) -> str | None:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(field):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def cpu_name() -> str:
    return _cpuinfo("model name") or platform.processor() or platform.machine()


def device_name(device: Any) -> str:
    """The GPU's name, or the CPU model: what a person reads as 'where it ran'."""
    import torch

    device = torch.device(device)
    return torch.cuda.get_device_name(device) if device.type == "cuda" else cpu_name()


def use_deterministic_algorithms() -> None:
    """`deterministic=true`: the same seed gives the same run, bit for bit (on one machine, one thread count)."""
    import os

    import torch

    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")  # cuBLAS needs it before its first call
    torch.use_deterministic_algorithms(True)
    torch.backends.cudnn.benchmark = False


def cpu_flags() -> list[str]:
    return (_cpuinfo("flags") or "").split()


def bf16_emulated(device: Any, flags: list[str] | None = None) -> str | None:
    """Why bf16 would be emulated on `device`, in words; None where it runs natively (CPU: AMX-BF16 or
    AVX512-BF16; CUDA: compute capability 8.0 or more)."""
    import torch

    device = torch.device(device)
    if device.type == "cuda":
        major, minor = torch.cuda.get_device_capability(device)
        if major >= 8:
            return None
        return f"{torch.cuda.get_device_name(device)} has compute capability {major}.{minor}, under 8.0"
    if device.type == "cpu":
        if set(cpu_flags() if flags is None else flags) & set(BF16_CPU_FLAGS):
            return None
        return f"{cpu_name()} has neither AMX-BF16 nor AVX512-BF16"
    return f"bf16 on {device.type} devices is not known to be native"


def resolve_precision(precision: str, device: Any) -> str:
    """`auto` is fp32 on every device: the official pixel code ran fp32 with no autocast, and bf16 changes the
    maths (Q values of a few hundred round to whole units, tanh saturates), so it is a speed setting a user
    opts into. `bf16` asked for where it is emulated is kept, with one warning: there it is slower, not faster."""
    if precision not in PRECISIONS:
        from drq_pref.foundations.errors import DrqPrefError

        raise DrqPrefError(f"unknown precision {precision!r}: choose one of {', '.join(PRECISIONS)}")
    if precision in ("auto", "fp32"):
        return "fp32"
    emulated = bf16_emulated(device)
    if emulated:
        warn_once(f"precision=bf16 is emulated here ({emulated}) and slower than fp32 (an update took about 10x "
                  f"as long on an AVX2-only AMD EPYC); precision=fp32 is faster here")
    return precision


def set_tf32(enabled: bool) -> dict[str, bool]:
    """TF32 for CUDA matmuls and cuDNN convolutions in fp32 maths. `True` is torch 1.11's default for both, the
    torch the official pixel code ran (torch 1.12 turned it off for matmuls): the numerics of the paper's
    numbers. `False` is strict fp32. Returns both flags as set, for run_info.json; a CPU ignores them."""
    import torch

    torch.backends.cuda.matmul.allow_tf32 = enabled
    torch.backends.cudnn.allow_tf32 = enabled
    return {"tf32_matmul": bool(torch.backends.cuda.matmul.allow_tf32),
            "tf32_cudnn": bool(torch.backends.cudnn.allow_tf32)}


def configure_torch(device: Any, num_threads: int | None, deterministic: bool, tf32: bool) -> dict[str, bool]:
    """torch as a run asks for it: its thread count, determinism, cuDNN's autotuning (it picks the fastest
    convolution for a batch's shape once, and the pick may differ between runs: off when deterministic), TF32, and
the current GPU (`cuda:N`).
    Returns the TF32 flags as set (`set_tf32`)."""
    import torch

    if num_threads:
        torch.set_num_threads(int(num_threads))
    if deterministic:
        use_deterministic_algorithms()
    torch.backends.cudnn.benchmark = device.type == "cuda" and not deterministic
    if device.type == "cuda" and device.index is not None:  # events and streams default to the current GPU: the
        torch.cuda.set_device(device)  # run's, so a timing event or a staging copy's event is on the run's stream
    return set_tf32(tf32)


def nvidia_gpus() -> list[str]:
    """The NVIDIA GPUs the kernel driver knows of, whatever torch or CUDA_VISIBLE_DEVICES make of them."""
    root = Path("/proc/driver/nvidia/gpus")
    try:
        return sorted(p.name for p in root.iterdir()) if root.is_dir() else []
    except OSError:
        return []


def why_no_cuda() -> str | None:
    """Why torch trains on the CPU on a machine that has an NVIDIA GPU (None: no GPU, or torch sees one)."""
    import os

    import torch

    if not nvidia_gpus() or torch.cuda.is_available():
        return None
    if torch.version.cuda is None:
        return f"this torch ({torch.__version__}) is a CPU build; README.md, 'Install', says how to get a CUDA one"
    if os.environ.get("CUDA_VISIBLE_DEVICES", None) == "":
        return "CUDA_VISIBLE_DEVICES is empty (a launcher that gave this job no GPU?)"
    return f"torch's CUDA {torch.version.cuda} cannot use it (is the driver older than that CUDA needs?)"
