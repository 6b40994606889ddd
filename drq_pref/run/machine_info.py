"""What a run was measured on, for run_info.json: the host, the device and its name, torch's threads, the CPU and
its flags, the GPU it trains on, the renderer that draws its frames (the facts themselves:
foundations/machine.py)."""
from __future__ import annotations

import os
import socket
from typing import Any

from drq_pref.envs.rendering import gl_strings
from drq_pref.foundations.machine import cpu_flags, cpu_name, device_name, nvidia_gpus


def machine_info(device: Any) -> dict[str, Any]:
    """For run_info.json: the CPU and its flags, the GPU a run trains on, the renderer it draws with."""
    import torch

    device = torch.device(device)
    gpu = None
    if device.type == "cuda":
        major, minor = torch.cuda.get_device_capability(device)
        gpu = {"name": torch.cuda.get_device_name(device), "capability": f"{major}.{minor}",
               "memory_gb": round(torch.cuda.get_device_properties(device).total_memory / 2**30, 1),
               "cuda": torch.version.cuda}
    return {"device": str(device), "device_name": device_name(device), "host": socket.gethostname(),
            "torch_threads": torch.get_num_threads(), "cpu": cpu_name(), "cpu_flags": cpu_flags(), "gpu": gpu, "nvidia_gpus": nvidia_gpus(),
            "cuda_visible_devices": os.environ.get("CUDA_VISIBLE_DEVICES"), "gl": gl_strings()}
