"""A run's life on disk: its directory, a checkpoint of every registered part, and resuming from it.

Parts register under a name (the agent, the replay buffer, the reward source, the random generators, the loop's
counters); a checkpoint holds each part's `state_dict()` under its name, and a resume loads each back. A new part
registers itself here instead of being written into the trainer's save and restore.
"""
from __future__ import annotations

import json
import os
import platform
import random
from pathlib import Path
from typing import Any, Callable, Protocol

import numpy as np
import torch

from drq_pref.run import checkpoint
from drq_pref.run.checkpoint_format import array_name, columns_of
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.foundations.files import git_commit
from drq_pref.foundations.folder import Folder
from drq_pref.foundations.untrusted import read_json

Loaded = tuple[dict[str, Any], dict[str, np.ndarray], dict[str, Any]]


class Part(Protocol):
    def state_dict(self) -> Any: ...
    def load_state_dict(self, state: Any) -> Any: ...


class StatePart:
    """A part made of two functions, for state that is not one object's (the loop's counters)."""

    def __init__(self, get: Callable[[], Any], put: Callable[[Any], None]):
        self.state_dict, self.load_state_dict = get, put


def check_counters(counters: dict[str, Any]) -> None:
    """A checkpoint's loop counters are counts and seconds (a stranger's could hold anything): ValueError, which
    the restore reports as a checkpoint that does not fit."""
    for name in ("step", "episode", "updates", "last_episode_length", "rollbacks"):
        if type(counters[name]) is not int or counters[name] < 0:
            raise ValueError(f"counter {name} is {counters[name]!r}, not a count")
    if not isinstance(counters.get("total_time"), (int, float)):
        raise ValueError(f"counter total_time is {counters.get('total_time')!r}, not seconds")


class RandomState:
    """Every random generator a step draws from: Python's, NumPy's and torch's global ones, the envs', and the
    generator of the one GPU the run trains on (not every visible GPU's: a checkpoint written on a 4-GPU node
    resumes on a 1-GPU one)."""

    def __init__(self, device: torch.device | None = None, **envs: Any):
        self.device = device if device is not None and device.type == "cuda" else None
        self.envs = envs

    def state_dict(self) -> dict[str, Any]:
        return {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state(),
                "device": torch.cuda.get_rng_state(self.device) if self.device is not None else None,
                **{name: env.get_rng_state() for name, env in self.envs.items()}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        random.setstate(state["python"])
        np.random.set_state(state["numpy"])
        torch.set_rng_state(state["torch"])
        if state["device"] is not None and self.device is not None:
            torch.cuda.set_rng_state(state["device"], self.device)
        for name, env in self.envs.items():
            env.set_rng_state(state[name])

    @staticmethod
    def seed(seed: int) -> None:
        random.seed(seed)
        np.random.seed(seed)
        torch.manual_seed(seed)


def prepare_run_dir(run_dir: Path, resume: bool) -> Folder:
    """The run's folder, held open for every write of the run; refuses to write into someone else's run, and to
    resume what has no checkpoint."""
    holds_run = run_dir.exists() and any(
        os.path.lexists(run_dir / name)
        for name in ("train.csv", "eval.csv", "checkpoint", "checkpoint.old", "run_info.json", "labels")
    )
    if resume:
        if checkpoint.find(run_dir) is None:
            raise DrqPrefError(f"resume=true but {run_dir} holds no checkpoint to resume from")
    elif holds_run and checkpoint.find(run_dir) is None:
        raise DrqPrefError(f"{run_dir} holds a run that stopped before its first checkpoint: delete it (nothing in "
                           f"it can be resumed) or choose another run_dir")
    elif holds_run:
        raise DrqPrefError(f"{run_dir} already holds a run: pass resume=true to continue it, or choose another run_dir")
    folder = Folder.open(run_dir, create=True, what="run_dir")
    try:  # a folder that cannot be written is one line now, not a traceback at the first log row
        folder.write(".write_test", b"")
        folder.remove(".write_test")
    except OSError as exc:
        folder.close()
        raise DrqPrefError(f"cannot write to run_dir {run_dir}: {exc.strerror or exc}") from None
    return folder


def lock_holder(fd: int) -> str:
    """Who holds the flock on the open file `fd`, as the kernel says (/proc/locks: the pid, and its command), not as
    the file says: a stranger's run may have left any text in `run.lock`."""

    st = os.fstat(fd)
    want = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    try:
        with open("/proc/locks") as f:
            fields = [line.split() for line in f.read(1 << 20).splitlines()]
    except OSError:
        return "another process"
    pids = [row[4] for row in fields if len(row) > 5 and row[1] == "FLOCK" and row[5] == want and row[4].isdigit()]
    if not pids:
        return "another process"
    try:
        with open(f"/proc/{pids[0]}/cmdline", "rb") as f:
            command = " ".join(f.read(4096).decode("utf-8", "replace").split("\0")).strip()
    except OSError:
        command = ""
    shown = "".join(c if c.isprintable() else "?" for c in command)[:120]
    return f"pid {pids[0]}" + (f" ({shown})" if shown else "")


class RunLock:
    """One trainer per run directory: an exclusive lock on `run.lock`, held for the run's life, so that two
    trainers (`resume=true` twice, a requeued sweep job beside a live one) can never interleave their rows or
    checkpoints. The file names the holder; the kernel drops the lock when its process ends, however it ends."""

    NAME = "run.lock"

    def __init__(self, run: Folder):
        import fcntl
        import socket
        import time

        self.file = run.open_locked_file(self.NAME)
        try:
            fcntl.flock(self.file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = lock_holder(self.file.fileno())
            self.file.close()
            raise DrqPrefError(f"{run.path} is in use by {holder}: one trainer per run directory (wait for it to "
                               f"end, or choose another run_dir)") from None
        self.file.seek(0)
        self.file.truncate()
        self.file.write(f"pid {os.getpid()} on {socket.gethostname()} since {time.strftime('%Y-%m-%d %H:%M:%S')}\n"
                        .encode())
        self.file.flush()

    def release(self) -> None:
        if not self.file.closed:
            self.file.close()  # closing the descriptor releases the lock


def versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for pkg in ("drq_pref", "torch", "numpy", "mujoco", "dm-control", "metaworld", "hydra-core"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "not installed"
    out["git_commit"] = git_commit() or "unknown"
    return out


class RunState:
    """The run directory and its checkpoints. `identity` (task, method, buffer size) must match on resume."""

    def __init__(self, run_dir: Path, resume: bool, identity: dict[str, Any], num_train_frames: int):
        self.run_dir, self.identity = run_dir, identity
        self.parts: dict[str, tuple[Part, bool]] = {}
        self.last_frame = 0  # the frame of the newest checkpoint this process wrote or loaded
        # loaded before anything is created, so that a damaged checkpoint fails cleanly
        self.pending: Loaded | None = checkpoint.load(run_dir) if resume and checkpoint.find(run_dir) else None
        if self.pending is not None:
            meta = self.pending[2]
            self._check_fits(meta)
            if meta["frame"] >= num_train_frames:
                raise DrqPrefError(f"{run_dir} already reached num_train_frames={num_train_frames} (frame "
                                   f"{meta['frame']}): nothing to resume; raise num_train_frames to train on")

    def prepare(self, resume: bool) -> Folder:
        """The run's folder, made or found, and locked for this process: every write of the run goes into it."""
        self.folder = prepare_run_dir(self.run_dir, resume)
        self.lock = RunLock(self.folder)
        return self.folder

    def release(self) -> None:
        lock = getattr(self, "lock", None)
        if lock is not None:
            lock.release()

    def register(self, name: str, part: Part, arrays: bool = False) -> None:
        """`arrays`: the part's state_dict is (state, large arrays), which go beside the state as .npy files. An
        older checkpoint is migrated to hold every part's state (`checkpoint_format.py`)."""
        self.parts[name] = (part, arrays)

    def save(self, frame: int, meta: dict[str, Any]) -> None:
        state, arrays = {}, {}
        for name, (part, has_arrays) in self.parts.items():
            if has_arrays:
                state[name], part_arrays = part.state_dict()
                arrays.update({array_name(name, k): v for k, v in part_arrays.items()})
            else:
                state[name] = part.state_dict()
        checkpoint.save(self.folder, state, arrays, {"frame": frame, **meta, **self.identity})
        self.last_frame = frame

    def restore(self, loaded: Loaded | None = None) -> dict[str, Any]:
        """Loads every part from `loaded` (default: the checkpoint found at start); returns its meta."""
        state, arrays, meta = loaded if loaded is not None else self.pending
        try:
            for name, (part, has_arrays) in self.parts.items():
                if has_arrays:
                    part.load_state_dict(state[name], columns_of(name, arrays))
                else:
                    part.load_state_dict(state[name])
        except DrqPrefError as exc:  # a part's own check of what it loads (foundations/weights.py)
            raise DrqPrefError(f"checkpoint in {self.run_dir}: {exc}") from None
        except (KeyError, RuntimeError, ValueError) as exc:
            raise DrqPrefError(f"checkpoint in {self.run_dir} does not fit this run ({type(exc).__name__}: {exc})") from None
        self.last_frame = meta["frame"]
        return meta

    def rollback(self) -> dict[str, Any]:
        return self.restore(checkpoint.load(self.run_dir))

    def newest_frame(self) -> int | None:
        found = checkpoint.find(self.run_dir)
        return checkpoint.read_meta(found)["frame"] if found is not None else None

    def write_info(self, info: dict[str, Any]) -> None:
        """run_info.json: the resolved config, versions and machine; `resumes` counts the restarts."""
        try:
            resumes = read_json(self.run_dir / "run_info.json").get("resumes", 0) + 1 \
                if self.folder.expect("run_info.json") else 0
        except (DrqPrefError, AttributeError, TypeError):  # emptied by a crash of an older version, which wrote it in place
            resumes = 1
        self.folder.write("run_info.json", json.dumps({**info, "versions": versions(), "resumes": resumes},
                                                           indent=2) + "\n")

    def _check_fits(self, meta: dict[str, Any]) -> None:
        for key, value in self.identity.items():
            if key == "method" and meta.get(key) != value:
                raise DrqPrefError(f"checkpoint is of method {meta.get(key)!r}, not {value!r}")
            if meta.get(key) != value:
                raise DrqPrefError(f"checkpoint has {key}={meta.get(key)!r} but the config says {value!r}")
