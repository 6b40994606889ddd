"""A run's record read back, without building anything: its settings (run_info.json), its newest checkpoint's
state and meta, and from them the replay buffer and the preference store. What an export and another run's reward
model read; `saved_run.SavedRun` builds the environment, agent and ensemble on top."""
from __future__ import annotations

from pathlib import Path
from typing import Any

from drq_pref.foundations.errors import DrqPrefError
from drq_pref.run import checkpoint
from drq_pref.run.checkpoint_format import columns_of, replay_arrays
from drq_pref.run.run_info import read_config


class SavedState:
    def __init__(self, run_dir: str | Path, checkpoint_path: str | Path | None = None):

        from drq_pref.run.settings import check_saved

        self.run_dir = Path(run_dir)
        self.config = check_saved(read_config(self.run_dir), str(self.run_dir / "run_info.json"))
        path = Path(checkpoint_path) if checkpoint_path is not None else checkpoint.find(self.run_dir)
        if path is None or not (path / "meta.json").is_file():
            raise DrqPrefError(f"no checkpoint in {checkpoint_path or self.run_dir} (a checkpoint folder holds "
                               f"meta.json and state.pt)")
        self.checkpoint = path
        self.state, _, self.meta = checkpoint.load_at(path, arrays=False)
        if self.meta.get("task_name") != self.config.task_name:
            raise DrqPrefError(f"checkpoint {path} is of task {self.meta.get('task_name')!r}, but {self.run_dir} "
                               f"trains {self.config.task_name!r}")

    @property
    def frame(self) -> int:
        return int(self.meta["frame"])

    def replay(self) -> Any:
        """The checkpoint's replay buffer, its arrays read through a memory map (a run's frames can be many GB, and
        only the buffer's own copy of them is held)."""
        import numpy as np

        from drq_pref.rl.replay import ReplayBuffer

        files = columns_of("replay", {p.stem: p for p in self.checkpoint.glob("*.npy")})
        if not isinstance(self.state.get("replay"), dict) or not {"frames", "actions"} <= set(files):
            raise DrqPrefError(f"the checkpoint {self.checkpoint} holds no replay buffer: the pairs' frames are gone")
        try:
            arrays = {name: np.load(p, mmap_mode="r", allow_pickle=False) for name, p in files.items()}
        except (OSError, ValueError) as exc:
            raise DrqPrefError(f"checkpoint {self.checkpoint} is unreadable ({type(exc).__name__}: {exc}); it may be "
                               f"corrupted") from None
        cfg, frames, state = self.config, arrays["frames"], self.state["replay"]
        arrays = replay_arrays(self.meta, state, arrays, str(self.checkpoint))
        self._check_rows(state, arrays)
        try:
            buffer = ReplayBuffer(state["capacity"], (frames.shape[1] * cfg.frame_stack, *frames.shape[2:]),
                                  arrays["actions"].shape[1:], cfg.frame_stack, cfg.nstep, cfg.discount)
            buffer.load_state_dict(state, arrays)
        except (KeyError, TypeError, ValueError, IndexError, MemoryError) as exc:
            raise DrqPrefError(f"checkpoint {self.checkpoint}'s replay buffer does not fit its arrays "
                               f"({type(exc).__name__}: {str(exc)[:120]})") from None
        return buffer

    def _check_rows(self, state: dict[str, Any], arrays: dict[str, Any]) -> None:
        """The buffer's counters agree with the rows its arrays hold (capacity and total are only numbers in a
        file: a buffer is sized by them, and every row index is drawn from them)."""
        capacity, total, committed = (state.get(k) for k in ("capacity", "total", "committed"))
        counts = [capacity, total, total if committed is None else committed]
        held = {name: len(a) for name, a in arrays.items() if name != "scenes"}
        if any(type(c) is not int or c < 0 for c in counts) or committed is not None and committed > total or \
                capacity != self.config.replay_buffer_size or set(held.values()) != {min(total, capacity)}:
            raise DrqPrefError(f"checkpoint {self.checkpoint}'s replay buffer says capacity {capacity!r}, total "
                               f"{total!r}, committed {committed!r}, and its arrays hold {sorted(set(held.values()))} "
                               f"rows (replay_buffer_size {self.config.replay_buffer_size}): they do not agree")

    @property
    def feedback_state(self) -> dict[str, Any]:
        """What the checkpoint holds of preference learning: the store, the ensemble, the sessions so far."""
        state = self.state.get("reward_source")
        if not isinstance(state, dict) or not isinstance(state.get("store"), dict):
            raise DrqPrefError(f"{self.run_dir} learns no reward from preferences (method "
                               f"{self.meta.get('method')!r}): it has no labelled pairs")
        return state

    def preference_store(self) -> Any:
        """The labelled pairs as the run's preference store held them at the checkpoint."""
        import numpy as np

        from drq_pref.preference.preference_store import PreferenceStore

        store = PreferenceStore(int(self.config.feedback.segment), int(self.config.reward.time_shift))
        store.load_state_dict({k: np.asarray(v) if k.startswith(("starts", "targets")) else v
                               for k, v in self.feedback_state["store"].items()})
        return store
