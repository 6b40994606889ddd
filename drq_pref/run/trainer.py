"""The one training loop: act, step, store, update, evaluate, checkpoint (DrQ-v2's order of a step)."""
from __future__ import annotations

import sys
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from drq_pref.envs import TimeStep
from drq_pref.envs.pixel_env import SimulatorDiverged
from drq_pref.envs.rendering import check_renderer_fits
from drq_pref.foundations.files import CSVLog
from drq_pref.foundations.machine import configure_torch
from drq_pref.foundations.preemption import EvaluationStopped, LabellingStopped, RunStopped, StopRequests
from drq_pref.foundations.timing import TIMING_FIELDS, DeviceClock, PhaseTimer
from drq_pref.rl.agent import resolve_device
from drq_pref.rl.evaluation import Evaluations
from drq_pref.rl.phases import Timeline
from drq_pref.rl.update_metrics import PendingMetrics
from drq_pref.run.allocator import keep_freed_memory
from drq_pref.run.build import build_agent, build_env, build_replay, build_reward_source, build_unsupervised, \
    check_reward_source
from drq_pref.run.settings import recorded, validate
from drq_pref.run.cost_estimate import RunEstimate
from drq_pref.run.episode import EpisodeUnderWay
from drq_pref.run.guards import DivergenceGuard, DivergenceLog, Diverged, stopped
from drq_pref.run.logs import EVAL_FIELDS, PHASE_METRICS, TRAIN_FIELDS, Scalars
from drq_pref.run.machine_info import machine_info
from drq_pref.run.progress import Progress, announce
from drq_pref.run.run_state import RandomState, RunState, StatePart, check_counters
from drq_pref.run.warm_up import warm_up


class Trainer:
    def __init__(self, cfg: DictConfig):
        validate(cfg)
        self.cfg = cfg
        self.run_dir = Path(cfg.run_dir)
        self.run_state = RunState(self.run_dir, cfg.resume, {"task_name": cfg.task_name, "replay_buffer_size":
                                  cfg.replay_buffer_size, "method": cfg.method.name}, cfg.num_train_frames)
        self.train_env, self.eval_env = build_env(cfg), build_env(cfg)
        handed = check_reward_source(cfg, self.train_env)  # read once, before the run directory is touched
        self.folder = self.run_state.prepare(cfg.resume)  # every write of the run goes into it
        self.malloc_tuned = keep_freed_memory() if cfg.tune_malloc else False
        self.device = resolve_device(cfg.device)
        check_renderer_fits(self.device, cfg.allow_software_rendering)
        self.tf32 = configure_torch(self.device, cfg.num_threads, cfg.deterministic, cfg.tf32)
        RandomState.seed(cfg.seed)
        self.replay = build_replay(cfg, self.train_env, self.device)
        self.agent = build_agent(cfg, self.train_env, self.device)
        self.timer = PhaseTimer(DeviceClock() if self.device.type == "cuda" else None)  # no sync of its own
        self.pending = PendingMetrics(cfg.metrics_every_updates or (32 if self.device.type == "cuda" else 1))
        self.source = build_reward_source(cfg, self.replay, self.agent, self.timer, self.folder, handed)
        self.timeline = Timeline.from_settings(cfg)
        self.unsupervised = build_unsupervised(cfg, self.timeline, self.train_env, self.agent, self.replay)
        self.divergences = DivergenceLog(self.folder)
        self.guard = DivergenceGuard.from_settings(cfg, self.source.reward_bound(self.train_env), lambda event: (
            self.divergences.write(event, self.step, "train_on")))
        self.stop_requested = lambda: False  # outside train(): nothing listens for stops
        self.recent_returns: deque[float] = deque(maxlen=10)  # true returns, for the teacher's margin
        self.step = self.episode = self.updates = self.rollbacks = self.last_episode_length = 0
        self.elapsed_before = 0.0  # wall time of earlier sessions of this run
        self.open_episode = EpisodeUnderWay(self.train_env, self.replay, self.timer)
        self.evaluations = Evaluations(self.agent, self.eval_env, self.source, cfg.num_eval_episodes)
        for name, part in (("agent", self.agent), ("replay", self.replay),
                           ("rng", RandomState(self.device, train_env=self.train_env, eval_env=self.eval_env)),
                           ("counters", StatePart(self._counters, self._load_counters)),
                           ("open_episode", self.open_episode), ("guard", self.guard),
                           ("reward_source", self.source), ("eval_start", self.evaluations),
                           *([("unsupervised", self.unsupervised)] if self.unsupervised else [])):
            self.run_state.register(name, part, arrays=name == "replay")
        if self.run_state.pending is not None:
            self.run_state.restore()
        self.train_log = CSVLog(self.folder, "train.csv", TRAIN_FIELDS + (PHASE_METRICS if self.unsupervised else ()))
        self.eval_log = CSVLog(self.folder, "eval.csv", EVAL_FIELDS)
        self.timing_log = CSVLog(self.folder, "timing.csv", TIMING_FIELDS)
        self.logs = [self.train_log, self.eval_log, self.timing_log, *self.source.open_logs(self.folder)]
        if self.run_state.pending is not None:
            self._truncate_logs()
        resolved = recorded(cfg)  # no secret in what the run records
        self.scalars = Scalars.from_settings(cfg, self.folder, resolved)
        people = self.source.waits_for_people
        self.progress = Progress(self.timeline, self.frame, "people" if people else "teacher", cfg.progress_bar)
        self.timer.listener = self.progress
        self.estimate = RunEstimate(cfg, self.device, self.run_dir, self.train_env.episode_length, people)
        warmed = warm_up(cfg, self.eval_env, self.agent, self.replay) if cfg.warm_up else None  # before any clock
        self.run_state.write_info({"config": resolved, "precision": self.agent.precision, **self.tf32,
                                   **machine_info(self.device), "replay_on_device": self.replay.mirror is not None,
                                   "malloc_tuned": self.malloc_tuned, "parameters": self.agent.param_counts(),
                                   "warm_up_s": warmed, "phases": self.timeline.spans()})

    def _truncate_logs(self) -> None:
        """Drop the rows a resumed (or rolled back) run will write again."""
        self.train_log.truncate_after(self.frame)
        self.timing_log.truncate_after(self.frame)
        self.eval_log.truncate_after(self.frame - 1)  # the eval at this frame, if due, runs again
        self.source.truncate_logs(self.frame)

    # ------------------------------------------------------------------ guarded training
    def _on_divergence(self, event: Diverged) -> TimeStep:
        """Log it; then roll back to the last checkpoint with fresh random draws, or stop."""
        newest = self.run_state.newest_frame()
        rollback = (self.cfg.on_divergence == "rollback" and newest is not None
                    and self.rollbacks < self.cfg.guard.max_rollbacks)
        self.divergences.write(event, self.step, "rollback" if rollback else "stop")
        if not rollback:
            self.close()
            raise stopped(event, self.cfg.on_divergence, self.rollbacks, newest)
        rollbacks = self.rollbacks + 1  # counted across the checkpoints it goes back to
        elapsed, phases = self.total_time(), self.timer.state_dict()  # time spent stays spent
        self.run_state.rollback()
        self.rollbacks = rollbacks
        self.elapsed_before, self._start = elapsed, time.time()
        self.timer.load_state_dict(phases)
        self._truncate_logs()
        RandomState.seed(self.cfg.seed + 7919 * self.rollbacks)  # the same draws would diverge the same way
        self.replay.rng = np.random.default_rng(self.cfg.seed + 7919 * self.rollbacks)
        return self.open_episode.carry_on_or_begin(self.frame)

    # ------------------------------------------------------------------ bookkeeping
    @property
    def frame(self) -> int:
        return self.step * self.cfg.action_repeat

    @property
    def last_checkpoint_frame(self) -> int:
        return self.run_state.last_frame

    def write_timing(self, wait: bool = False) -> None:
        self.timer.collect(wait)  # the update's device time, of the updates that have finished (`wait`: all)
        self.timing_log.write({"frame": self.frame, "step": self.step, "updates": self.updates,
                               "total_time": self.total_time(), **self.timer.row()})

    def total_time(self) -> float:
        return self.elapsed_before + time.time() - self._start

    # ------------------------------------------------------------------ checkpoints
    @property
    def checkpoints(self) -> bool:
        """checkpoint_every_frames=0: none at all (a benchmark, a device check), so a stop loses the run."""
        return self.cfg.checkpoint_every_frames > 0

    def save_checkpoint(self) -> None:
        self.read_metrics()  # a checkpoint holds what every update so far measured
        if not self.checkpoints:
            return
        with self.timer.phase("checkpoint"):
            for log in (*self.logs, self.divergences):  # the rows it counts reach the disk first
                log.sync()
            self.run_state.save(self.frame, {"step": self.step, "episode": self.episode})

    def _counters(self) -> dict[str, Any]:
        return {"step": self.step, "episode": self.episode, "updates": self.updates, "total_time": self.total_time(),
                "recent_returns": list(self.recent_returns), "last_episode_length": self.last_episode_length,
                "rollbacks": self.rollbacks, "phase_seconds": self.timer.state_dict()}

    def _load_counters(self, counters: dict[str, Any]) -> None:
        check_counters(counters)
        self.step, self.episode = counters["step"], counters["episode"]
        self.updates, self.elapsed_before = counters["updates"], counters["total_time"]
        self.recent_returns.clear()  # a rollback drops the returns of the timeline it abandons
        self.recent_returns.extend(counters["recent_returns"])
        self.rollbacks, self.last_episode_length = counters["rollbacks"], counters["last_episode_length"]
        self.timer.load_state_dict(counters["phase_seconds"])

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, stoppable: bool = False) -> dict[str, Any]:
        """`stoppable`: a stop signal abandons it between episodes (EvaluationStopped), to be played again whole."""
        with self.timer.phase("eval"):
            video = (self.folder.sub("videos", create=True), f"eval_{self.frame}.mp4") if self.cfg.save_video else None
            means = self.evaluations.run(self.frame, self.step, video, self.timer.detail,
                                         self.stop_requested if stoppable else None)
            row = {"frame": self.frame, "step": self.step, "episode": self.episode, **means,
                   "total_time": self.total_time()}
            self.eval_log.write(row)
            self.scalars.write("eval", row, self.frame)
            if video is not None and video[0].exists(video[1]):
                self.scalars.video("eval/video", video[0] / video[1], self.frame)
            self.progress.evaluated(row["episode_return"])
            return row

    # ------------------------------------------------------------------ training
    def run_updates(self, count: int) -> None:
        phase = "unsupervised" if self.unsupervised and self.unsupervised.covers(self.frame) else "update"
        update = self.unsupervised.update if phase == "unsupervised" else self.agent.update_on_device
        with self.timer.phase(phase):  # the phase's own update (timed apart: the cost model's own row), or DrQ-v2's
            for _ in range(count):
                metrics = update(self.source.sample_batch(self.cfg.batch_size, self.frame), self.step)
                self.updates += 1
                if self.pending.add(metrics, self.frame):
                    self.read_metrics()

    def read_metrics(self) -> None:
        """What the pending updates measured, each seen by the guard, the reward source and the episode's
        means in the order they ran."""
        for frame, metrics in self.pending.read():
            self.guard.check_update(metrics, frame, bounded=not self.timeline.in_unsupervised(frame))
            self.source.after_update(metrics)
            self.open_episode.stats.add_metrics(metrics)

    def mean_recent_return(self) -> float:
        return float(np.mean(self.recent_returns)) if self.recent_returns else 0.0

    def log_scalars(self, group: str, row: dict[str, Any]) -> None:
        self.scalars.write(group, row, self.frame)

    def _end_episode(self, time_step: TimeStep) -> None:
        self.read_metrics()
        self.episode += 1
        stats = self.open_episode.stats
        self.recent_returns.append(stats.episode_return)
        self.last_episode_length = stats.length
        self.source.end_episode()
        seconds = time.time() - stats.start
        row = {"frame": self.frame, "step": self.step, "episode": self.episode,
               "episode_return": stats.episode_return, "episode_length": stats.length, "success": time_step.success,
               "fps": stats.length * self.cfg.action_repeat / max(seconds, 1e-9), "total_time": self.total_time(),
               "buffer_size": len(self.replay), **stats.mean_metrics()}
        self.train_log.write(row)
        self.scalars.write("train", row, self.frame)
        if self.frame < self.cfg.num_train_frames:  # the run's last row comes after its final eval and checkpoint
            self.write_timing()
            self.progress.refine(self.estimate, self.frame, self.updates)
        if self.checkpoints and self.frame - self.last_checkpoint_frame >= self.cfg.checkpoint_every_frames:
            self.save_checkpoint()

    def train(self) -> dict[str, Any]:
        """Steps until the budget is spent or a stop signal arrives; a divergence stops or rolls back."""
        cfg = self.cfg
        self._start = time.time()
        if cfg.progress_bar:
            print(announce(self.progress, self.estimate, cfg, self.run_dir, self.device, self.agent.precision,
                           self.frame, self.train_env), file=sys.stderr, flush=True)
        bar = self.progress
        self.last_eval: dict[str, Any] = {}
        time_step = self.open_episode.carry_on_or_begin(self.frame)
        with StopRequests() as stop:
            self.stop_requested = lambda: stop.signum is not None
            self.source.start(self.stop_requested)
            while True:
                try:
                    if self.frame < cfg.num_train_frames and stop.signum is None:
                        time_step = self._train_step(time_step)
                    else:  # the updates not yet read are checked here, inside the guard, not in the last checkpoint
                        self.read_metrics()
                        if self.frame >= cfg.num_train_frames:
                            stop.signum = None  # a stop after the last step: the run finishes (final eval, checkpoint)
                        if stop.signum is None and cfg.num_eval_episodes:
                            self.last_eval = self.evaluate()  # inside the guard too: its simulator may diverge
                        break
                except Diverged as event:
                    time_step = self._on_divergence(event)
                except SimulatorDiverged as error:  # never trained on: nothing written from the diverged state
                    time_step = self._on_divergence(Diverged(self.frame, str(error)))
                except LabellingStopped:
                    break  # the checkpoint written as the session began is where a resume picks it up
                except EvaluationStopped:
                    self.save_checkpoint()  # with what this step did before its evaluation (a feedback session)
                    break
                bar.advance(self.frame)
            if self.frame != self.last_checkpoint_frame:
                self.save_checkpoint()
            self.write_timing(wait=True)
            bar.close()
            self.close()
        if stop.signum is not None:
            raise RunStopped(stop.signum, self.frame, checkpointed=self.checkpoints)
        return self.last_eval

    def _train_step(self, time_step: TimeStep) -> TimeStep:
        """DrQ-v2's step order: (feedback session), evaluate, act, update, step the env, store."""
        cfg = self.cfg
        updated = self.source.before_step(self)
        if self.step % (cfg.eval_every_frames // cfg.action_repeat or 1) == 0 and cfg.num_eval_episodes:
            # not after a first session's burst of updates: a resume could not tell they stood in for this step's
            self.read_metrics()  # inside the guard: a stopped evaluation's checkpoint finds none left to check
            self.last_eval = self.evaluate(stoppable=not updated)
        with self.timer.phase("act"):
            action = self.agent.act(time_step.observation, self.step, eval_mode=False)
        # what this step's phase owes (rl/phases.py) × the source's ratio; no phase (nor its events) for none
        if not updated and self.timeline.updates_at(self.frame, self.step):
            self.run_updates(self.source.replay_ratio())
        with self.timer.phase("env"):
            time_step = self.train_env.step(action)
            self.replay.add(time_step)
        self.open_episode.stats.add_step(time_step.reward)
        self.step += 1
        if time_step.last():
            self._end_episode(time_step)
            time_step = self.open_episode.begin()
        return time_step

    def close(self) -> None:
        for part in (self.divergences, self.timing_log, self.train_log, self.eval_log, self.scalars, self.source):
            part.close()
        self.run_state.release()
