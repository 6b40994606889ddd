"""The wall-clock cost model: per-phase unit costs measured on a short run, projected onto a full budget.

A run's cost is a sum over phases of (unit cost × how often the schedule does it). The schedule is known in
advance (steps, updates, evaluations, feedback sessions and their sizes, buffer size at each relabel); only
CER's resets, which raise the replay ratio until feedback ends, are random: the model takes their rate from
the measured run (resets per session after the first) or, where that run saw fewer than two sessions, assumes
a reset at every session after the first (an upper bound).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from drq_pref.foundations.files import read_rows
from drq_pref.foundations.timing import DEVICE_FIELDS, PHASES as TIMED
from drq_pref.rl.phases import FeedbackPlan, Timeline
from drq_pref.run.run_info import read_info


@dataclass(frozen=True)
class Schedule:
    frames: int
    action_repeat: int
    seed_frames: int
    update_every: int
    eval_every: int
    eval_episodes: int
    episode_length: int  # agent steps
    capacity: int
    learned: bool = False
    every_frames: int = 1  # the feedback section's names
    max_feedback: int = 0
    queries_per_session: int = 1
    epochs: int = 1
    cer: bool = False
    max_replay_ratio: int = 1
    reset_rate: float = 0.0
    epoch_fraction: float = 1.0  # reward epochs run / epochs allowed (training stops early at reward.stop_accuracy)
    first_session_updates: int = 0  # the burst after the first session, in place of that step's update
    retrain: bool = False  # a reset session trains the reward and relabels twice (cer.order train_reset_retrain)
    retrain_fraction: float = 1.0  # epochs a retraining runs / epochs allowed (its heads start afresh)
    batch_size: int = 16  # reward minibatch (labelled pairs)
    unlabeled_batch: int = 0  # SURF: unlabelled pairs each minibatch adds, whatever its labelled size

    unsup_frames: int = 0  # PEBBLE's unsupervised pre-training, after the seed frames

    @property
    def steps(self) -> int:
        return self.frames // self.action_repeat

    @property
    def timeline(self) -> Timeline:
        """The run's phases, by the rule the run itself follows (`rl/phases.py`)."""
        plan = FeedbackPlan(self.every_frames, self.max_feedback, self.queries_per_session) if self.learned else None
        return Timeline(self.action_repeat, self.frames, self.seed_frames, self.unsup_frames, self.update_every, plan)

    def session_frames(self) -> list[int]:
        """Frames of the feedback sessions."""
        return self.timeline.session_frames(self.episode_length * self.action_repeat)

    def labels_after(self) -> list[int]:
        return [min((k + 1) * self.queries_per_session, self.max_feedback) for k in range(len(self.session_frames()))]

    def replay_ratios(self) -> list[float]:
        """Expected replay ratio after each session (1 after the last: feedback has ended)."""
        labels = self.labels_after()
        ratios = []
        for k, asked in enumerate(labels):
            resets = self.reset_rate * k if self.cer else 0.0
            ratios.append(1.0 if asked >= self.max_feedback else min(1.0 + resets, self.max_replay_ratio))
        return ratios

    def unsupervised_updates(self) -> int:
        """The unsupervised phase's updates, one a step (their own unit: a random encoder and a kNN more)."""
        return self.timeline.unsupervised_updates()

    def updates(self) -> float:
        """DrQ-v2's agent updates: one per `update_every` steps from the transition on, × the ratio in force."""
        line = self.timeline
        update_steps = line.regular_update_steps
        total = 0.0
        bounds = self.session_frames()
        if not bounds:
            return total + update_steps(0, self.frames)
        total += update_steps(0, bounds[0])
        if self.first_session_updates:  # in place of that step's update, where it has one
            first_step = line.transition_frame // self.action_repeat
            total += self.first_session_updates - (first_step % self.update_every == 0)
        for k, ratio in enumerate(self.replay_ratios()):
            end = bounds[k + 1] if k + 1 < len(bounds) else self.frames
            total += ratio * update_steps(bounds[k], end)
        return total

    def evaluations(self) -> int:
        periodic = math.ceil(self.frames / self.eval_every) if self.eval_episodes else 0
        return periodic + (1 if self.eval_episodes else 0)

    def retrains(self) -> list[float]:
        """Expected retrainings (and second relabels) of each session: the reset rate where a reset session
        trains again (never at the first session)."""
        again = self.reset_rate if self.cer and self.retrain else 0.0
        return [again if k else 0.0 for k in range(len(self.session_frames()))]

    def relabelled_transitions(self) -> float:
        return sum((1 + n) * min(f // self.action_repeat, self.capacity)
                   for n, f in zip(self.retrains(), self.session_frames()))

    def pairs_per_epoch(self, labels: int) -> int:
        """Pairs forwarded in one epoch over `labels` labelled pairs: SURF adds a fixed unlabelled slice to
        every minibatch, short or full."""
        return labels + self.unlabeled_batch * math.ceil(labels / self.batch_size)

    def reward_pair_epochs(self) -> float:
        """Pairs × epochs run over all sessions; τ crops of a pair share its forward pass, so τ adds none.
        Epochs run are `epoch_fraction` of those allowed (`retrain_fraction` for a reset's retraining): the
        short run's share, since early stopping depends on how the labels fit, which no schedule knows."""
        return sum(self.pairs_per_epoch(labels) * self.epochs * (self.epoch_fraction + n * self.retrain_fraction)
                   for n, labels in zip(self.retrains(), self.labels_after()))

    def expected_resets(self) -> float:
        return self.reset_rate * max(len(self.session_frames()) - 1, 0) if self.cer else 0.0


@dataclass(frozen=True)
class UnitCosts:
    """Seconds per unit of each phase."""
    env_step: float = 0.0
    act_step: float = 0.0
    update: float = 0.0
    unsup_update: float = 0.0  # an update of the unsupervised phase (0: not measured, billed as an update)
    eval_step: float = 0.0
    inference_step: float = 0.0
    sampling_session: float = 0.0
    labelling_session: float = 0.0
    reward_pair_epoch: float = 0.0
    relabel_transition: float = 0.0
    reset: float = 0.0
    other_step: float = 0.0  # what no phase timer covers (logging, bookkeeping), per agent step


# what the model projects: every timed phase but checkpoints (how often to write one is the user's choice), and
# the time no phase covers
PHASES = (*(p for p in TIMED if p != "checkpoint"), "other")


def project(units: UnitCosts, s: Schedule) -> dict[str, float]:
    """Seconds per phase for schedule `s`."""
    sessions = len(s.session_frames())
    seconds = {
        "env": units.env_step * s.steps,
        "act": units.act_step * s.steps,
        "update": units.update * s.updates(),
        "unsupervised": (units.unsup_update or units.update) * s.unsupervised_updates(),
        "eval": units.eval_step * s.evaluations() * s.eval_episodes * s.episode_length,
        "reward_inference": units.inference_step * s.steps if s.learned else 0.0,
        "sampling": units.sampling_session * sessions,
        "labelling": units.labelling_session * sessions,
        "reward_train": units.reward_pair_epoch * s.reward_pair_epochs(),
        "relabel": units.relabel_transition * s.relabelled_transitions(),
        "reset": units.reset * s.expected_resets(),
        "other": units.other_step * s.steps,
    }
    return {phase: seconds[phase] for phase in PHASES}  # a phase the timer adds must be projected too


def schedule_of(cfg: dict[str, Any], episode_length: int, frames: int | None = None,
                reset_rate: float = 0.0, epoch_fraction: float = 1.0, retrain_fraction: float = 1.0) -> Schedule:
    learned = bool(cfg["reward"]["learned"])
    ssl = cfg["reward"].get("semi_supervised", {})
    return Schedule(
        frames=frames or cfg["num_train_frames"], action_repeat=cfg["action_repeat"],
        seed_frames=cfg["num_seed_frames"], unsup_frames=cfg.get("num_unsup_frames", 0),
        update_every=cfg["update_every_steps"],
        eval_every=cfg["eval_every_frames"], eval_episodes=cfg["num_eval_episodes"], episode_length=episode_length,
        capacity=cfg["replay_buffer_size"], learned=learned, every_frames=cfg["feedback"]["every_frames"],
        max_feedback=cfg["feedback"]["max_feedback"], queries_per_session=cfg["feedback"]["queries_per_session"],
        epochs=cfg["reward"]["epochs"], cer=bool(cfg["cer"]["enabled"]),
        max_replay_ratio=cfg["cer"]["max_replay_ratio"], reset_rate=reset_rate, epoch_fraction=epoch_fraction,
        first_session_updates=cfg["feedback"].get("first_session", {}).get("updates", 0) if learned else 0,
        retrain=cfg["cer"].get("order") == "train_reset_retrain", retrain_fraction=retrain_fraction,
        batch_size=cfg["reward"]["batch_size"],
        # a record from before `batch_ratio` drew μ unlabelled pairs per labelled one: proportional, in the unit
        unlabeled_batch=ssl["batch_ratio"] * cfg["reward"]["batch_size"] if ssl.get("enabled") and "batch_ratio" in ssl
        else 0)


@dataclass
class MeasuredRun:
    cfg: dict[str, Any]
    schedule: Schedule  # what the run actually did
    units: UnitCosts
    seconds: dict[str, float]  # measured per phase, over the whole run
    total_time: float
    counts: dict[str, float]  # how many of each unit the run did: a unit it never did was not measured
    window: tuple[int, int] = (0, 0)  # the frames the per-step units come from (`steady_window`)
    warmed_up: bool = False  # the run paid its one-time costs before its clock started (warm_up=true)
    reset_rate_assumed: bool = False  # under two sessions: a reset at every later session, not a measured rate

    def full_budget(self) -> Schedule:
        return replace(self.schedule, frames=int(self.cfg["num_train_frames_full"]))


PER_STEP = {"env_step": "env", "act_step": "act", "update": "update", "inference_step": "reward_inference"}


def steady_window(rows: list[dict[str, str]], seed_frames: int, warmed_up: bool) -> int:
    """The timing row the steady state starts at: the first at or past the seed frames (where updates begin),
    or, for a run that was not warmed up, the first after some updates ran (those carried the one-time costs);
    -1 (from the run's start) when no such row comes before the last."""
    for k, row in enumerate(rows[:-1]):
        if int(row["frame"]) >= seed_frames and (warmed_up or int(row["updates"]) > 0):
            return k
    return -1


def measure(run_dir: Path, full_frames: int) -> MeasuredRun:
    """Unit costs of a finished run, from its timing.csv, feedback.csv, eval.csv and run_info.json.

    The per-step units (env, act, update, reward inference, the time no phase covers) come from the steady window:
    the difference between the last timing row and `steady_window`'s, so neither the seed frames (no update)
    nor the first updates' one-time costs are multiplied onto a full budget. A session's units come from its
    sessions (warm_up=true pays their one-time costs ahead). On a GPU an update's kernels run beside the next
    environment step and the next action waits for what is left of them (`update_device_s`, CUDA events, is
    their device time): that wait moves from `act` to the update, so the update is billed what it cost the loop
    and the per-step total stays the measured one."""
    info = read_info(run_dir)
    cfg = dict(info["config"], num_train_frames_full=full_frames)
    rows = read_rows(run_dir / "timing.csv")
    timing = rows[-1]
    warmed_up = bool(cfg.get("warm_up")) and info.get("warm_up_s") is not None
    # the steady state starts where DrQ-v2's updates do: after the seed and unsupervised frames
    first = steady_window(rows, int(cfg["num_seed_frames"]) + int(cfg.get("num_unsup_frames", 0)), warmed_up)
    before = rows[first] if first >= 0 else {k: "0" for k in timing}
    since = {k: float(timing[k] or 0) - float(before.get(k) or 0) for k in timing
             if k not in ("frame", "step", "updates")}
    seconds = {k[:-2]: float(v) for k, v in timing.items() if k.endswith("_s") and k not in DEVICE_FIELDS}
    steps, updates = int(timing["step"]), int(timing["updates"])
    window_steps, window_updates = steps - int(before["step"]), updates - int(before["updates"])
    steady = {phase: since[f"{phase}_s"] for phase in PER_STEP.values()}
    # checkpoints are left out of the model: how often to write one is the user's choice, not the method's
    steady_other = since["total_time"] - sum(v for k, v in since.items() if k.endswith("_s") and k not in DEVICE_FIELDS)
    device = since.get("update_device_s", 0.0)
    if str(info.get("device", "cpu")).startswith("cuda") and device > steady["update"]:
        # what the actions waited for: at most what they took beyond their own cost, which the seed rows show
        # (there nothing is queued); the rest of the device time ran beside the env step and cost no wall time
        own = float(before["act_s"]) / int(before["step"]) * window_steps if int(before["step"]) else 0.0
        waited = min(device - steady["update"], max(steady["act"] - own, 0.0))
        steady["act"] -= waited
        steady["update"] += waited
    train = read_rows(run_dir / "train.csv")
    episode_length = int(train[0]["episode_length"])
    sessions = read_rows(run_dir / "feedback.csv")
    resets = sum(int(r["reset"]) for r in sessions)
    reset_rate = resets / (len(sessions) - 1) if len(sessions) >= 2 else 1.0
    labels = [int(r["labels_total"]) for r in sessions]
    max_epochs = int(cfg["reward"]["epochs"])
    run_epochs = [int(r["reward_epochs"]) if r.get("reward_epochs") else max_epochs for r in sessions]
    retrained = [bool(int(r["reset"])) and cfg["cer"].get("order") == "train_reset_retrain" for r in sessions]
    retrain_epochs = [int(r.get("retrain_epochs") or 0) for r in sessions]
    allowed = sum(labels) * max_epochs
    epoch_fraction = sum(n * e for n, e in zip(labels, run_epochs)) / allowed if allowed else 1.0
    allowed_again = sum(n * max_epochs for n, again in zip(labels, retrained) if again)
    # a retraining starts from fresh heads, as the first session's training starts from a fresh model: without
    # a measured one, its share is taken to be the first session's
    retrain_fraction = (sum(n * e for n, e in zip(labels, retrain_epochs)) / allowed_again if allowed_again
                        else (run_epochs[0] / max_epochs if sessions else 1.0))
    schedule = schedule_of(cfg, episode_length, frames=int(timing["frame"]), reset_rate=reset_rate,
                           epoch_fraction=epoch_fraction, retrain_fraction=retrain_fraction)
    pair_epochs = sum(schedule.pairs_per_epoch(n) * (e + again)
                      for n, e, again in zip(labels, run_epochs, retrain_epochs))
    evals = len(read_rows(run_dir / "eval.csv"))
    relabelled = sum((1 + again) * min(int(r["frame"]) // schedule.action_repeat, schedule.capacity)
                     for r, again in zip(sessions, retrained))
    unsup = schedule.unsupervised_updates()
    counts = {"env_step": steps, "act_step": steps, "update": updates - unsup, "unsup_update": unsup,
              "eval_step": evals * schedule.eval_episodes * episode_length, "inference_step": steps,
              "sampling_session": len(sessions), "labelling_session": len(sessions), "reward_pair_epoch": pair_epochs,
              "relabel_transition": relabelled, "reset": resets, "other_step": steps}
    seconds.setdefault("unsupervised", 0.0)  # a record from before the phase was timed apart
    per_session = {"unsup_update": "unsupervised", "eval_step": "eval", "sampling_session": "sampling", "labelling_session": "labelling",
                   "reward_pair_epoch": "reward_train", "relabel_transition": "relabel", "reset": "reset"}
    units = {unit: seconds[phase] / counts[unit] if counts[unit] else 0.0 for unit, phase in per_session.items()}
    window_counts = {"env_step": window_steps, "act_step": window_steps, "update": window_updates,
                     "inference_step": window_steps}
    units |= {unit: steady[phase] / window_counts[unit] if window_counts[unit] else 0.0
              for unit, phase in PER_STEP.items()}
    units["other_step"] = max(steady_other, 0.0) / window_steps if window_steps else 0.0
    if window_updates == 0 and updates - unsup:  # a window with no update in it: the whole run's, one-time costs
        units["update"] = seconds["update"] / (updates - unsup)
    return MeasuredRun(cfg, schedule, UnitCosts(**units), seconds, float(timing["total_time"]), counts,
                       (int(before["frame"]), int(timing["frame"])), warmed_up, len(sessions) < 2 and schedule.cer)
