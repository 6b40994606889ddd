"""What a run writes as it goes: its CSV logs' columns, and optionally its scalars to TensorBoard and W&B (the
CSV files themselves: foundations/files.py; what it shows a person: progress.py)."""
from __future__ import annotations

import math
import os
import secrets
import time
from pathlib import Path
from typing import Any

from drq_pref.foundations.folder import Folder
from drq_pref.rl.unsupervised import COLUMNS as UNSUPERVISED_COLUMNS

TRAIN_FIELDS = ("frame", "step", "episode", "episode_return", "episode_length", "success", "fps", "total_time",
                "buffer_size", "critic_loss", "actor_loss", "actor_q", "batch_reward")
EVAL_FIELDS = ("frame", "step", "episode", "episode_return", "success", "episode_length", "total_time", "critic_q",
               "reward_overestimation")


class TensorBoard:
    def __init__(self, log_dir: Folder | None):
        """`log_dir`: a folder already made and checked (no link); TensorBoard writes its files there by path."""
        self._writer = None
        if log_dir is not None:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(str(log_dir.path))

    def write(self, prefix: str, row: dict[str, Any], frame: int) -> None:
        if self._writer is None:
            return
        for key, value in row.items():
            if isinstance(value, (int, float)) and key != "frame":
                self._writer.add_scalar(f"{prefix}/{key}", value, frame)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()


class WandB:
    """Weights & Biases beside TensorBoard (`use_wandb=true`): the same scalars, and the eval videos. Offline
    (files under RUN_DIR/wandb, for `wandb sync` later) where W&B cannot be reached, as on most cluster nodes.
    A resumed run continues the same W&B run: its id is kept in RUN_DIR/wandb_id."""

    def __init__(self, run: Folder, config: dict[str, Any], project: str, entity: str | None, mode: str,
                 name: str):
        try:
            import wandb
        except ImportError:
            from drq_pref.foundations.errors import DrqPrefError

            raise DrqPrefError("use_wandb=true needs the wandb package: pip install -e '.[wandb]'") from None
        kept = run.read_bytes("wandb_id", 64).decode("ascii", "replace").strip() if run.expect("wandb_id") else ""
        run_id = kept if kept.isalnum() else secrets.token_hex(4)
        run.write("wandb_id", run_id + "\n")
        run.sub("wandb", create=True).close()  # W&B writes under it by path: made here, a link there refused
        self.mode = wandb_mode(mode)
        self.run = wandb.init(project=project, entity=entity, name=name, id=run_id, resume="allow", dir=str(run.path),
                              config=config, mode=self.mode, settings=wandb.Settings(silent=True))
        self._video = wandb.Video

    def write(self, prefix: str, row: dict[str, Any], frame: int) -> None:
        scalars = {f"{prefix}/{k}": v for k, v in row.items() if isinstance(v, (int, float)) and k != "frame"}
        self.run.log({**scalars, "frame": frame})

    def video(self, key: str, path: Path, frame: int) -> None:
        self.run.log({key: self._video(str(path), format="mp4"), "frame": frame})

    def close(self) -> None:
        where = self.run.dir
        self.run.finish()
        if self.mode == "offline":
            import sys

            print(f"drq-pref-train: W&B ran offline; upload with: wandb sync {Path(where).parent}", file=sys.stderr)


def wandb_mode(mode: str) -> str:
    """auto: online where an API key is set and W&B answers within 3 s, else offline; WANDB_MODE wins."""
    if os.environ.get("WANDB_MODE"):
        return os.environ["WANDB_MODE"]
    if mode != "auto":
        return mode
    if not os.environ.get("WANDB_API_KEY") and not (Path.home() / ".netrc").exists():
        return "offline"
    import socket

    try:
        socket.create_connection(("api.wandb.ai", 443), timeout=3).close()
        return "online"
    except OSError:
        return "offline"


class Scalars:
    """Every place a run's scalars go (TensorBoard, W&B): the trainer writes once."""

    def __init__(self, *sinks: Any):
        self.sinks = [s for s in sinks if s is not None]

    @classmethod
    def from_settings(cls, cfg: Any, run: Folder, resolved: dict[str, Any]) -> "Scalars":
        """TensorBoard with `use_tb`, W&B with `use_wandb` (the run named `<task>/<method>/seed_<seed>`)."""
        return cls(TensorBoard(run.sub("tb", create=True)) if cfg.use_tb else None, WandB(
            run, resolved, cfg.wandb.project, cfg.wandb.entity, cfg.wandb.mode,
            f"{cfg.task_name}/{cfg.method.name}/seed_{cfg.seed}") if cfg.use_wandb else None)

    def write(self, prefix: str, row: dict[str, Any], frame: int) -> None:
        for sink in self.sinks:
            sink.write(prefix, row, frame)

    def video(self, key: str, path: Path, frame: int) -> None:
        for sink in self.sinks:
            if hasattr(sink, "video"):
                sink.video(key, path, frame)

    def close(self) -> None:
        for sink in self.sinks:
            sink.close()


METRICS = ("critic_loss", "actor_loss", "actor_q", "batch_reward")  # agent update means in train.csv
PHASE_METRICS = UNSUPERVISED_COLUMNS  # means over the updates that measured them: a phase's own


class EpisodeStats:
    """What train.csv reports of the episode under way."""

    def __init__(self) -> None:
        self.episode_return, self.length, self.start = 0.0, 0, time.time()
        self.metric_sums, self.updates = dict.fromkeys(METRICS, 0.0), 0
        self.phase_sums: dict[str, tuple[float, int]] = {}

    def add_step(self, reward: float) -> None:
        self.episode_return += reward
        self.length += 1

    def add_metrics(self, metrics: dict[str, float]) -> None:
        for key in METRICS:
            self.metric_sums[key] += metrics[key]
        self.updates += 1
        for key in PHASE_METRICS:
            if key in metrics:
                total, count = self.phase_sums.get(key, (0.0, 0))
                self.phase_sums[key] = (total + metrics[key], count + 1)

    def mean_metrics(self) -> dict[str, float]:
        means = {k: v / self.updates for k, v in self.metric_sums.items()} if self.updates else {}
        return means | {k: total / count for k, (total, count) in self.phase_sums.items()}

    def state_dict(self) -> dict[str, Any]:
        state = {"episode_return": self.episode_return, "length": self.length,
                 "metric_sums": dict(self.metric_sums), "updates": self.updates}
        return state | ({"phase_sums": dict(self.phase_sums)} if self.phase_sums else {})

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.episode_return, self.length = state["episode_return"], state["length"]
        self.metric_sums, self.updates = dict(state["metric_sums"]), state["updates"]
        sums = {k: (float(t), int(c)) for k, (t, c) in state.get("phase_sums", {}).items() if k in PHASE_METRICS}
        if any(c <= 0 or not math.isfinite(t) for t, c in sums.values()):  # a stranger's checkpoint: no 0/0 later
            raise ValueError("the episode's phase metrics are not finite sums over a positive count")
        self.phase_sums = sums
