import os
import sys
from pathlib import Path

import pytest
import torch
from real_buffers import cartpole_steps, three_episodes

os.environ.setdefault("MUJOCO_GL", "egl")
# One torch thread: tiny networks gain nothing from two, and on a shared machine a second thread that has to
# wait for a busy core makes small ops a hundred times slower (OpenMP spin-waits).
torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def train_cmd() -> list[str]:
    return [str(BIN / "drq-pref-train")]


@pytest.fixture(scope="module")
def filled():
    """Three real cartpole episodes of EPISODE steps (the last one cut short by hand as a time limit)."""
    return three_episodes()


@pytest.fixture(scope="module")
def episode():
    """(env, buffer): 30 real cartpole steps at 32 pixels, to cut label clips from."""
    return cartpole_steps()
