"""The one training loop: act, step, store, update, evaluate, checkpoint (DrQ-v2's order of a step)."""
from __future__ import annotations

import json
import platform
from collections import deque
import random
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from drq_pref import checkpoint
from drq_pref.agent import DrQV2Agent, resolve_device
from drq_pref.allocator import keep_freed_memory
from drq_pref.config import validate
from drq_pref.envs import TimeStep, make_env
from drq_pref.errors import DrqPrefError
from drq_pref.feedback import FEEDBACK_FIELDS, Feedback
from drq_pref.guards import DIVERGENCE_FIELDS, DivergenceGuard, Diverged
from drq_pref.machine import cpu_name
from drq_pref.preemption import LabellingStopped, RunStopped, StopRequests
from drq_pref.logs import EVAL_FIELDS, TRAIN_FIELDS, CSVLog, TensorBoard, progress_bar
from drq_pref.replay import ReplayBuffer
from drq_pref.timing import TIMING_FIELDS, PhaseTimer

METRICS = ("critic_loss", "actor_loss", "actor_q", "batch_reward")


class EpisodeStats:
    """What train.csv reports of the episode under way."""

    def __init__(self) -> None:
        self.episode_return, self.length, self.start = 0.0, 0, time.time()
        self.metric_sums, self.updates = dict.fromkeys(METRICS, 0.0), 0

    def add_step(self, reward: float) -> None:
        self.episode_return += reward
        self.length += 1

    def add_metrics(self, metrics: dict[str, float]) -> None:
        for key in METRICS:
            self.metric_sums[key] += metrics[key]
        self.updates += 1

    def mean_metrics(self) -> dict[str, float]:
        return {k: v / self.updates for k, v in self.metric_sums.items()} if self.updates else {}

    def state_dict(self) -> dict[str, Any]:
        return {"episode_return": self.episode_return, "length": self.length,
                "metric_sums": dict(self.metric_sums), "updates": self.updates}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.episode_return, self.length = state["episode_return"], state["length"]
        self.metric_sums, self.updates = dict(state["metric_sums"]), state["updates"]


def prepare_run_dir(run_dir: Path, resume: bool) -> None:
    """Refuse to write into someone else's run; refuse to resume what has no checkpoint."""
    holds_run = run_dir.exists() and any(
        (run_dir / name).exists() for name in ("train.csv", "eval.csv", "checkpoint", "checkpoint.old", "run_info.json")
    )
    if resume:
        if checkpoint.find(run_dir) is None:
            raise DrqPrefError(f"resume=true but {run_dir} holds no checkpoint to resume from")
    elif holds_run and checkpoint.find(run_dir) is None:
        raise DrqPrefError(f"{run_dir} holds a run that stopped before its first checkpoint: delete it (nothing in "
                           f"it can be resumed) or choose another run_dir")
    elif holds_run:
        raise DrqPrefError(f"{run_dir} already holds a run: pass resume=true to continue it, or choose another run_dir")
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        probe = run_dir / ".write_test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise DrqPrefError(f"cannot write to run_dir {run_dir}: {exc.strerror or exc}") from None


def versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for pkg in ("drq_pref", "torch", "numpy", "mujoco", "dm-control", "metaworld", "hydra-core"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "not installed"
    try:
        repo = Path(__file__).resolve().parents[1]
        out["git_commit"] = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True,
                                           text=True, timeout=5).stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        out["git_commit"] = "unknown"
    return out


def use_deterministic_algorithms() -> None:
    """`deterministic=true`: the same seed gives the same run, bit for bit (on one machine, one thread count)."""
    import os

    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")  # cuBLAS needs it before its first call
    torch.use_deterministic_algorithms(True)
    torch.backends.cudnn.benchmark = False


class Trainer:
    def __init__(self, cfg: DictConfig):
        validate(cfg)
        self.cfg = cfg
        self.run_dir = Path(cfg.run_dir)
        # Load the checkpoint before anything is created, so a corrupted one fails cleanly.
        self._resume_from = checkpoint.load(self.run_dir) if cfg.resume and checkpoint.find(self.run_dir) else None
        if self._resume_from is not None:
            self._check_checkpoint_fits(self._resume_from[2])
            if self._resume_from[2]["frame"] >= cfg.num_train_frames:
                raise DrqPrefError(f"{self.run_dir} already reached num_train_frames={cfg.num_train_frames} (frame "
                                   f"{self._resume_from[2]['frame']}): nothing to resume; raise num_train_frames "
                                   f"to train on")
        env_kwargs = dict(action_repeat=cfg.action_repeat, frame_stack=cfg.frame_stack, image_size=cfg.image_size,
                          render_quality=cfg.render_quality)
        self.train_env = make_env(cfg.task_name, cfg.seed, **env_kwargs)
        self.eval_env = make_env(cfg.task_name, cfg.seed, **env_kwargs)
        if cfg.reward.learned:
            window = cfg.feedback.segment + 2 * cfg.reward.time_shift
            if window > self.train_env.episode_length:
                raise DrqPrefError(f"feedback.segment + 2 * reward.time_shift = {window} steps is longer than an "
                                   f"episode of {cfg.task_name} ({self.train_env.episode_length} agent steps)")
        prepare_run_dir(self.run_dir, cfg.resume)
        if cfg.num_threads:
            torch.set_num_threads(int(cfg.num_threads))
        if cfg.deterministic:
            use_deterministic_algorithms()
        self.malloc_tuned = keep_freed_memory() if cfg.tune_malloc else False
        self.device = resolve_device(cfg.device)
        self._seed(cfg.seed)
        obs_shape = self.train_env.observation_spec().shape
        action_shape = self.train_env.action_spec().shape
        self.replay = ReplayBuffer(cfg.replay_buffer_size, obs_shape, action_shape, cfg.frame_stack, cfg.nstep,
                                   cfg.discount, seed=cfg.seed)
        self.agent = DrQV2Agent(
            obs_shape, action_shape, self.device, lr=cfg.lr, feature_dim=cfg.feature_dim, hidden_dim=cfg.hidden_dim,
            critic_target_tau=cfg.critic_target_tau, num_expl_steps=cfg.num_expl_steps,
            update_every_steps=cfg.update_every_steps, stddev_schedule=cfg.stddev_schedule,
            stddev_clip=cfg.stddev_clip, precision=cfg.precision, channels_last=cfg.channels_last,
            compile=cfg.compile, seed=cfg.seed,
        )
        self.timer = PhaseTimer()
        self.feedback: Feedback | None = None
        if cfg.reward.learned:
            self.replay.auto_commit = False  # a step becomes sampleable once its predicted reward is in
            self.feedback = Feedback(cfg, self.replay, self.agent, cfg.seed, self.timer, self.run_dir)
        # one agent step's reward is bounded by the environment's, or by the ensemble's tanh
        reward_bound = 1.0 if cfg.reward.learned else self.train_env.max_step_reward
        self.guard = DivergenceGuard(cfg.guard.q_margin * reward_bound / (1 - cfg.discount),
                                     cfg.guard.min_reward_acc, cfg.guard.reward_patience)
        self.divergence_log: CSVLog | None = None
        self.rollbacks = 0
        self.recent_returns: deque[float] = deque(maxlen=10)  # true returns, for the teacher's margin
        self.last_episode_length = 0
        self.step = self.episode = self.updates = 0
        self.elapsed_before = 0.0  # wall time of earlier sessions of this run
        self.last_checkpoint_frame = 0
        self.episode_start_rng: Any = None  # the train env's RNG as the episode under way began
        self._open_episode: dict[str, Any] | None = None  # an unfinished episode a checkpoint holds
        if self._resume_from is not None:
            self._restore(*self._resume_from)
        self.train_log = CSVLog(self.run_dir / "train.csv", TRAIN_FIELDS)
        self.eval_log = CSVLog(self.run_dir / "eval.csv", EVAL_FIELDS)
        self.feedback_log = CSVLog(self.run_dir / "feedback.csv", FEEDBACK_FIELDS) if self.feedback else None
        self.timing_log = CSVLog(self.run_dir / "timing.csv", TIMING_FIELDS)
        if self._resume_from is not None:
            self._truncate_logs()
        self.tb = TensorBoard(self.run_dir / "tb" if cfg.use_tb else None)
        self._write_run_info()

    def _truncate_logs(self) -> None:
        """Drop the rows a resumed (or rolled back) run will write again."""
        self.train_log.truncate_after(self.frame)
        self.timing_log.truncate_after(self.frame)
        self.eval_log.truncate_after(self.frame - 1)  # the eval at this frame, if due, runs again
        if self.feedback_log is not None:
            self.feedback_log.truncate_after(self.frame - 1)

    # ------------------------------------------------------------------ guarded training
    def _on_divergence(self, event: Diverged) -> TimeStep:
        """Log it; then roll back to the last checkpoint with fresh random draws, or stop."""
        found = checkpoint.find(self.run_dir)
        rollback = (self.cfg.on_divergence == "rollback" and found is not None
                    and self.rollbacks < self.cfg.guard.max_rollbacks)
        if self.divergence_log is None:
            self.divergence_log = CSVLog(self.run_dir / "divergence.csv", DIVERGENCE_FIELDS)
        self.divergence_log.write({"frame": event.frame, "step": self.step, "reason": event.reason,
                                   "action": "rollback" if rollback else "stop"})
        if not rollback:
            self.close()
            kept = (f"the last checkpoint (frame {json.loads((found / 'meta.json').read_text())['frame']}) is kept"
                    if found is not None else "no checkpoint had been written")
            why = "" if self.cfg.on_divergence == "stop" else f" after {self.rollbacks} rollbacks"
            raise DrqPrefError(f"{event}; stopped{why} (on_divergence={self.cfg.on_divergence}); {kept}")
        rollbacks = self.rollbacks + 1  # counted across the checkpoints it goes back to
        elapsed, phases = self.total_time(), self.timer.state_dict()  # time spent stays spent
        self._restore(*checkpoint.load(self.run_dir))
        self.rollbacks = rollbacks
        self.elapsed_before, self._start = elapsed, time.time()
        self.timer.load_state_dict(phases)
        self._truncate_logs()
        self._seed(self.cfg.seed + 7919 * self.rollbacks)  # the same draws would diverge the same way
        self.replay.rng = np.random.default_rng(self.cfg.seed + 7919 * self.rollbacks)
        return self._continue_or_begin_episode()

    # ------------------------------------------------------------------ bookkeeping
    @property
    def frame(self) -> int:
        return self.step * self.cfg.action_repeat

    @staticmethod
    def _seed(seed: int) -> None:
        random.seed(seed)
        np.random.seed(seed)
        torch.manual_seed(seed)

    def _write_run_info(self) -> None:
        path = self.run_dir / "run_info.json"
        resumes = json.loads(path.read_text()).get("resumes", 0) + 1 if path.exists() else 0
        info = {
            "config": OmegaConf.to_container(self.cfg, resolve=True),
            "versions": versions(),
            "device": str(self.device),
            "device_name": torch.cuda.get_device_name(self.device) if self.device.type == "cuda" else cpu_name(),
            "cpu": cpu_name(),
            "host": socket.gethostname(),
            "torch_threads": torch.get_num_threads(),
            "malloc_tuned": self.malloc_tuned,
            "parameters": self.agent.param_counts(),
            "resumes": resumes,
        }
        path.write_text(json.dumps(info, indent=2) + "\n")

    def write_timing(self) -> None:
        self.timing_log.write({"frame": self.frame, "step": self.step, "updates": self.updates,
                               "total_time": self.total_time(), **self.timer.row()})

    def total_time(self) -> float:
        return self.elapsed_before + time.time() - self._start

    # ------------------------------------------------------------------ checkpoints
    def save_checkpoint(self) -> None:
        with self.timer.phase("checkpoint"):
            self._save_checkpoint()

    def _save_checkpoint(self) -> None:
        replay_state, replay_arrays = self.replay.state_dict()
        state = {
            "agent": self.agent.state_dict(),
            "replay": replay_state,
            "counters": {"step": self.step, "episode": self.episode, "updates": self.updates,
                         "total_time": self.total_time(),
                         "recent_returns": list(self.recent_returns), "last_episode_length": self.last_episode_length,
                         "rollbacks": self.rollbacks,
                         "phase_seconds": self.timer.state_dict()},
            "open_episode": ({"start_rng": self.episode_start_rng, "stats": self.stats.state_dict()}
                             if self.replay.episode_open else None),
            "guard": self.guard.state_dict(),
            "feedback": self.feedback.state_dict() if self.feedback is not None else None,
            "rng": {"python": random.getstate(), "numpy": np.random.get_state(), "torch": torch.get_rng_state(),
                    "cuda": torch.cuda.get_rng_state_all() if torch.cuda.is_available() else None,
                    "train_env": self.train_env.get_rng_state(), "eval_env": self.eval_env.get_rng_state()},
        }
        meta = {"frame": self.frame, "step": self.step, "episode": self.episode, "task_name": self.cfg.task_name,
                "method": self.cfg.method.name, "replay_buffer_size": self.cfg.replay_buffer_size}
        checkpoint.save(self.run_dir, state, {f"replay_{k}": v for k, v in replay_arrays.items()}, meta)
        self.last_checkpoint_frame = self.frame

    def _check_checkpoint_fits(self, meta: dict[str, Any]) -> None:
        for key in ("task_name", "replay_buffer_size"):
            if meta.get(key) != self.cfg[key]:
                raise DrqPrefError(f"checkpoint has {key}={meta.get(key)!r} but the config says {self.cfg[key]!r}")
        if meta.get("method") != self.cfg.method.name:
            raise DrqPrefError(f"checkpoint is of method {meta.get('method')!r}, not {self.cfg.method.name!r}")

    def _restore(self, state: dict[str, Any], arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        try:
            self.agent.load_state_dict(state["agent"])
            self.replay.load_state_dict(state["replay"], {k.removeprefix("replay_"): v for k, v in arrays.items()})
            rng = state["rng"]
            random.setstate(rng["python"])
            np.random.set_state(rng["numpy"])
            torch.set_rng_state(rng["torch"])
            if rng["cuda"] is not None and torch.cuda.is_available():
                torch.cuda.set_rng_state_all(rng["cuda"])
            self.train_env.set_rng_state(rng["train_env"])
            self.eval_env.set_rng_state(rng["eval_env"])
            counters = state["counters"]
            self.guard.load_state_dict(state.get("guard", {}))
            if self.feedback is not None:
                self.feedback.load_state_dict(state["feedback"])
        except (KeyError, RuntimeError, ValueError) as exc:
            raise DrqPrefError(f"checkpoint in {self.run_dir} does not fit this run ({type(exc).__name__}: {exc})") from None
        self.step, self.episode = counters["step"], counters["episode"]
        self.updates = counters.get("updates", 0)
        self.elapsed_before = counters["total_time"]
        self.recent_returns.clear()  # a rollback drops the returns of the timeline it abandons
        self.recent_returns.extend(counters.get("recent_returns", []))
        self.rollbacks = counters.get("rollbacks", self.rollbacks)
        self.last_episode_length = counters.get("last_episode_length", 0)
        self.timer.load_state_dict(counters.get("phase_seconds", {}))
        self.last_checkpoint_frame = self.frame
        self._open_episode = state.get("open_episode")

    # ------------------------------------------------------------------ evaluation
    def evaluate(self) -> dict[str, Any]:
        with self.timer.phase("eval"):
            return self._evaluate()

    def _evaluate(self) -> dict[str, Any]:
        cfg = self.cfg
        returns, successes, lengths, critic_q, overestimation = [], [], [], [], []
        video = [] if cfg.save_video else None
        self.agent.train(False)
        for episode in range(cfg.num_eval_episodes):
            time_step = self.eval_env.reset()
            total, length = 0.0, 0
            observations, actions = [], []
            while not time_step.last():
                if video is not None and episode == 0:
                    video.append(self.eval_env.render(256))
                action = self.agent.act(time_step.observation, self.step, eval_mode=True)
                observations.append(time_step.observation)
                actions.append(action)
                time_step = self.eval_env.step(action)
                total += time_step.reward
                length += 1
            returns.append(total)
            lengths.append(length)
            if time_step.success is not None:
                successes.append(time_step.success)
            obs, act = np.stack(observations), np.stack(actions).astype(np.float32)
            critic_q.append(float(self.agent.q_values(obs, act).mean()))
            if self.feedback is not None and total > 0:
                overestimation.append((self.feedback.scaled_return(obs, act, self.eval_env) - total) / total)
        self.agent.train(True)
        if video:
            import imageio

            (self.run_dir / "videos").mkdir(exist_ok=True)
            imageio.mimsave(self.run_dir / "videos" / f"eval_{self.frame}.mp4", video, fps=30, macro_block_size=1)
        row = {"frame": self.frame, "step": self.step, "episode": self.episode,
               "episode_return": float(np.mean(returns)) if returns else None,
               "success": float(np.mean(successes)) if successes else None,
               "episode_length": float(np.mean(lengths)) if lengths else None, "total_time": self.total_time(),
               "critic_q": float(np.mean(critic_q)) if critic_q else None,
               "reward_overestimation": float(np.mean(overestimation)) if overestimation else None}
        self.eval_log.write(row)
        self.tb.write("eval", row, self.frame)
        return row

    # ------------------------------------------------------------------ training
    def updates_due(self) -> int:
        """Agent updates this step: one every `update_every_steps` after the seed frames, × CER's replay ratio."""
        if self.frame < self.cfg.num_seed_frames or self.step % self.cfg.update_every_steps:
            return 0
        return self.feedback.replay_ratio() if self.feedback is not None else 1

    def sample_batch(self) -> dict[str, np.ndarray]:
        """A replay batch. With `replay_mixing.recent_ratio` = ω (QPA) each sample comes from the most recent
        episodes with probability ω, until the last feedback session has passed (`replay_mixing.until`)."""
        cfg, mixing, feedback = self.cfg, self.cfg.replay_mixing, self.feedback
        # the official code rebuilds its loader without mixing on the step after the last session
        mixing_on = mixing.recent_ratio > 0 and (
            mixing.until == "run_end" or feedback is None or feedback.active
            or feedback.last_session_frame == self.frame)
        n_recent = int(self.replay.rng.binomial(cfg.batch_size, mixing.recent_ratio)) if mixing_on else 0
        recent = self.replay.episodes(last=mixing.recent_episodes) if n_recent else []
        if not recent:
            return self.replay.sample(cfg.batch_size)
        index = np.concatenate([self.replay.sample_indices(cfg.batch_size - n_recent),
                                self.replay.sample_indices(n_recent, low=recent[0][0])])
        return self.replay.transitions(index)

    def feedback_session(self) -> bool:
        """Returns True when the session ran this step's agent updates itself (the first session's reset)."""
        if self.feedback.teacher.waits_for_people and self.frame != self.last_checkpoint_frame:
            self.save_checkpoint()  # people may take a while, and a stop while they label resumes from here
        mean_return = float(np.mean(self.recent_returns)) if self.recent_returns else 0.0
        row = self.feedback.session(self.frame, self.step, mean_return, self.last_episode_length or 1)
        self.feedback_log.write(row)
        self.tb.write("feedback", row, self.frame)
        finite = all(bool(torch.isfinite(p).all()) for p in self.feedback.ensemble.members.parameters())
        accuracy = row["retrain_acc"] if row["reset"] and row["retrain_epochs"] else row["reward_acc"]
        self.guard.check_reward(accuracy if finite else float("nan"), finite, self.frame)
        first = self.cfg.feedback.first_session
        if row["session"] != 1:
            return False
        # the official code after its first reward learning: a new critic, then a burst of updates at once
        if first.reset_critic:
            self.agent.reset_critic()
        if not first.updates:
            return False
        with self.timer.phase("update"):
            self._update(first.updates)
        self.feedback.forget_q()  # Q_max counts from here, as after a reset
        return True

    def _update(self, count: int) -> None:
        for _ in range(count):
            metrics = self.agent.update(self.sample_batch(), self.step)
            self.guard.check_update(metrics, self.frame)
            self.updates += 1
            if self.feedback is not None:
                self.feedback.observe_q(metrics["actor_q"])
            self.stats.add_metrics(metrics)

    def _begin_episode(self) -> TimeStep:
        with self.timer.phase("env"):
            self.episode_start_rng = self.train_env.get_rng_state()
            time_step = self.train_env.reset()
            self.replay.add(time_step)
        self.stats = EpisodeStats()
        return time_step

    def _continue_or_begin_episode(self) -> TimeStep:
        """After a resume: carry on with the episode the checkpoint was written in, exactly where it stood."""
        open_episode, self._open_episode = self._open_episode, None
        if open_episode is None:
            return self._begin_episode()
        replay = self.replay
        start, last = replay.episode_starts[-1], replay.total - 1
        if start < replay.oldest:  # a buffer smaller than an episode: its actions are gone, start afresh
            print(f"drq-pref-train: warning: the episode under way at frame {self.frame} is no longer held in the "
                  f"replay buffer; a new one begins (this resume is not exact)", file=sys.stderr, flush=True)
            return self._begin_episode()
        with self.timer.phase("env"):
            actions = replay.actions[np.arange(start + 1, last + 1) % replay.capacity]
            self.episode_start_rng = open_episode["start_rng"]
            time_step = self.train_env.replay_episode(self.episode_start_rng, actions,
                                                      replay.observations(np.array(last)))
        self.stats = EpisodeStats()
        self.stats.load_state_dict(open_episode["stats"])
        return time_step

    def _end_episode(self, time_step: TimeStep) -> None:
        self.episode += 1
        stats = self.stats
        self.recent_returns.append(stats.episode_return)
        self.last_episode_length = stats.length
        if self.feedback is not None:
            self.feedback.finish_episode()
        seconds = time.time() - stats.start
        row = {"frame": self.frame, "step": self.step, "episode": self.episode,
               "episode_return": stats.episode_return, "episode_length": stats.length, "success": time_step.success,
               "fps": stats.length * self.cfg.action_repeat / max(seconds, 1e-9), "total_time": self.total_time(),
               "buffer_size": len(self.replay), **stats.mean_metrics()}
        self.train_log.write(row)
        self.tb.write("train", row, self.frame)
        if self.frame < self.cfg.num_train_frames:  # the run's last row comes after its final eval and checkpoint
            self.write_timing()
        if self.frame - self.last_checkpoint_frame >= self.cfg.checkpoint_every_frames:
            self.save_checkpoint()

    def train(self) -> dict[str, Any]:
        """Steps until the budget is spent or a stop signal arrives; a divergence stops or rolls back."""
        cfg = self.cfg
        self._start = time.time()
        bar = progress_bar(cfg.progress_bar, cfg.num_train_frames, self.frame)
        self.last_eval: dict[str, Any] = {}
        time_step = self._continue_or_begin_episode()
        with StopRequests() as stop:
            if self.feedback is not None:
                self.feedback.teacher.should_stop = lambda: stop.signum is not None
            while self.frame < cfg.num_train_frames and stop.signum is None:
                evaluated = self.last_eval
                try:
                    time_step = self._train_step(time_step)
                except Diverged as event:
                    time_step = self._on_divergence(event)
                except LabellingStopped:
                    break  # the checkpoint written as the session began is where a resume picks it up
                bar.update(self.frame - bar.n)
                if self.last_eval is not evaluated:  # only after an evaluation, not on every step
                    bar.set_postfix(eval_return=f"{self.last_eval['episode_return']:.1f}", refresh=False)
            if self.frame >= cfg.num_train_frames:
                stop.signum = None  # a stop after the last step: the run finishes (its final eval and checkpoint)
            if stop.signum is None and cfg.num_eval_episodes:
                self.last_eval = self.evaluate()
            if self.frame != self.last_checkpoint_frame:
                self.save_checkpoint()
            self.write_timing()
            bar.close()
            self.close()
        if stop.signum is not None:
            raise RunStopped(stop.signum, self.frame)
        return self.last_eval

    def _train_step(self, time_step: TimeStep) -> TimeStep:
        """DrQ-v2's step order: (feedback session), evaluate, act, update, step the env, store."""
        cfg = self.cfg
        updated = self.feedback is not None and self.feedback.due(self.frame) and self.feedback_session()
        if self.step % (cfg.eval_every_frames // cfg.action_repeat or 1) == 0 and cfg.num_eval_episodes:
            self.last_eval = self.evaluate()
        with self.timer.phase("act"):
            action = self.agent.act(time_step.observation, self.step, eval_mode=False)
        if not updated:
            with self.timer.phase("update"):
                self._update(self.updates_due())
        with self.timer.phase("env"):
            time_step = self.train_env.step(action)
            self.replay.add(time_step)
        self.stats.add_step(time_step.reward)
        self.step += 1
        if time_step.last():
            self._end_episode(time_step)
            time_step = self._begin_episode()
        return time_step

    def close(self) -> None:
        if self.feedback_log is not None:
            self.feedback_log.close()
        if self.divergence_log is not None:
            self.divergence_log.close()
        self.timing_log.close()
        self.train_log.close()
        self.eval_log.close()
        self.tb.close()
        if self.feedback is not None:
            self.feedback.teacher.close()
