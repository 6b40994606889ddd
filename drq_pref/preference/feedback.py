"""The feedback session (paper Algorithm 3, lines 7–12) and the state it carries between sessions.

    sample queries → label them → decide on a reset (CER) → train the reward model → relabel the buffer

A method is a choice of parts: the sampler, the teacher, the reward learner, whether CER (or another reset rule)
runs, the temporal augmentation. The session is assembled here whole: the sampler, learner and reset rule built
by drq_pref.preference.parts from their sections (built-ins and your own alike), the ensemble started from the
members it is handed (another run's, frozen or not), the preference dataset kept to train on first (`reward.pretrain_from`); the teacher
comes built (`drq_pref.run.build`: people need a run directory).
"""
from __future__ import annotations

import math
import sys
from typing import Any, Callable

import numpy as np

from drq_pref.rl.agent import DrQV2Agent
from drq_pref.preference.cer import ResetRule, with_delta
from drq_pref.preference.parts import load_part, restore, state_of
from drq_pref.preference.preference_store import PreferenceStore
from drq_pref.rl.replay import ReplayBuffer
from drq_pref.preference.reward import RewardEnsemble
from drq_pref.preference.reward_learning import RewardTraining, relabel
from drq_pref.preference.samplers import SamplerContext, candidate_pool, policy_loglik
from drq_pref.rl.phases import Timeline, segments_held
from drq_pref.preference.surf import SemiSupervised
from drq_pref.preference.teachers import Question, Teacher
from drq_pref.foundations.timing import PhaseTimer

# what a teacher adds to its session's row through an optional `session_stats() -> dict` (people's agreement:
# drq_pref/human/agreement.py); NaN for a teacher without one, as the scripted ones; other keys are not logged
TEACHER_FIELDS = ("annotators", "labels_per_pair", "cohen_kappa", "fleiss_kappa", "majority_agreement",
                  "oracle_agreement")
FEEDBACK_FIELDS = ("frame", "session", "labels_total", "labels_session", "skipped", "sampler", "query_loglik",
                   "uniform_loglik", "reward_acc", "reward_epochs", "q_max", "threshold", "reset", "replay_ratio",
                   "reward_train_s", "relabel_s", "pseudo_label_share", "retrain_acc", "retrain_epochs",
                   *TEACHER_FIELDS)


class Feedback:
    """Everything preference learning adds to a DrQ-v2 run."""

    def __init__(self, feedback: Any, reward: Any, sampler: Any, cer: Any, teacher: Teacher, buffer: ReplayBuffer,
                 agent: DrQV2Agent, seed: int, timeline: Timeline, timer: PhaseTimer | None = None,
                 members: dict[str, Any] | None = None, frozen: bool = False,
                 dataset_loader: Callable[[], Any] | None = None):
        """`feedback`, `reward`, `sampler`, `cer`: those sections of the settings; `teacher`: who answers.
        `members`: the ensemble's starting weights (another run's, checked to fit; fresh Adam moments), never
        trained when `frozen` (no session asks for labels); `dataset_loader`: the loader of a preference dataset
        the ensemble trains on once, before all else."""
        self.schedule, self.rw, self.sampler, self.cer_order = feedback, reward, sampler, cer.order
        self.timeline = timeline  # where sessions may fall (rl/phases.py)
        self.buffer, self.agent, self.teacher = buffer, agent, teacher
        self.timer = timer or PhaseTimer()
        obs_shape = (buffer.frame_shape[0] * buffer.frame_stack, *buffer.frame_shape[1:])
        rw = reward
        self.ensemble = RewardEnsemble.from_settings(rw, obs_shape, agent.action_dim, agent.device, agent.precision,
                                                     agent.channels_last)
        if members is not None:
            self.ensemble.members.load_state_dict(members)
        self.store = PreferenceStore(feedback.segment, rw.time_shift)
        self.query_sampler = load_part("sampler", sampler.name, sampler, seed)
        # disagreement (PEBBLE's own rule) asks its first queries uniformly: an ensemble that has seen no label
        # disagrees at random
        self.first_sampler = ((sampler.name, self.query_sampler) if sampler.name != "disagreement"
                              else ("uniform", load_part("sampler", "uniform", sampler, seed)))
        self.learner = load_part("learner", reward.learner, reward, seed)
        self.cer: ResetRule | None = (load_part("rule", cer.rule, with_delta(cer, agent.action_dim), seed)
                                      if cer.enabled else None)
        self.ssl: SemiSupervised | None = None
        if rw.semi_supervised.enabled:
            ss = rw.semi_supervised
            self.ssl = SemiSupervised(PreferenceStore(feedback.segment, rw.time_shift), ss.ratio, ss.threshold,
                                      ss.weight, ss.batch_ratio)
        self.rng = np.random.default_rng(seed + 12345)
        self.seed = seed
        self.dataset_loader = dataset_loader
        self.trained_on_dataset = False
        self.sessions = 0
        self.labels_total = 0
        self.last_session_frame = -math.inf
        self.frozen = frozen
        self._waiting = False  # a due session waits for an episode long enough to hold a segment

    # ------------------------------------------------------------------ schedule
    @property
    def active(self) -> bool:
        """Feedback continues while the label budget lasts (never, for a frozen reward model from another run)."""
        return not self.frozen and self.labels_total < self.schedule.max_feedback

    @property
    def window(self) -> int:
        """Steps a stored query holds: its segment and the temporal augmentation's shift on both sides."""
        return self.store.window

    def due(self, frame: int) -> bool:
        """The timeline's rule (`rl/phases.py`). Where episodes end early (a Gymnasium env's `terminated`) a due
        session waits, step by step, until the query buffer holds an episode a window long; the wait is said
        once."""
        if not self.active or frame < self.timeline.next_session_frame(self.last_session_frame):
            return False
        held = self.buffer.episodes(last=self.sampler.query_buffer_episodes)
        if segments_held(held, self.window):
            self._waiting = False
            return True
        if not self._waiting:
            longest = max((n for _, n in held), default=0)
            print(f"drq-pref-train: feedback session {self.sessions + 1} waits from frame {frame}: no episode in "
                  f"the query buffer lasts {self.window} steps (the longest: {longest}); segments never cross an "
                  f"episode's end", file=sys.stderr, flush=True)
        self._waiting = True
        return False

    def replay_ratio(self) -> int:
        """Updates per update step: CER's raised ratio while feedback continues, 1 afterwards (Alg. 3, 13–15)."""
        return self.cer.replay_ratio if self.cer is not None and self.active else 1

    def observe_q(self, actor_q: float) -> None:
        if self.cer is not None:
            self.cer.observe(actor_q)

    def forget_q(self) -> None:
        if self.cer is not None:
            self.cer.q_max = -math.inf

    @property
    def dataset_pending(self) -> bool:
        return self.dataset_loader is not None and not self.trained_on_dataset

    def train_on_dataset(self, frame: int) -> dict[str, Any]:
        """reward.pretrain_from's one training (preference/dataset_training.py); its row for dataset_training.csv."""
        from drq_pref.preference.dataset_training import train_on_dataset

        row = train_on_dataset(self, self.dataset_loader(), self.seed, frame)
        self.trained_on_dataset = True
        return row

    # ------------------------------------------------------------------ the session
    def session(self, frame: int, step: int, mean_return: float, episode_length: int) -> dict[str, Any]:
        with self.timer.section(f"feedback session {self.sessions + 1}"):
            return self._session(frame, step, mean_return, episode_length)

    def _session(self, frame: int, step: int, mean_return: float, episode_length: int) -> dict[str, Any]:
        schedule, sp = self.schedule, self.sampler
        num_queries = min(schedule.queries_per_session, schedule.max_feedback - self.labels_total)
        segment = schedule.segment
        ctx = SamplerContext(self.buffer, self.agent, self.ensemble, step, self.rng, segment, self.rw.time_shift,
                             sp.query_buffer_episodes, sp.pool_scale, sp.alpha)
        sampler, sample = self.first_sampler if len(self.store) == 0 else (sp.name, self.query_sampler)
        with self.timer.phase("sampling"):
            query = sample(ctx, num_queries)
            uniform_draw = self.rng.choice(query.pool, size=min(2 * num_queries, len(query.pool)), replace=False)

        with self.timer.phase("labelling"):
            # a human session resumed after a stop answers the pairs it published then, not a new draw
            starts_1, starts_2, labels = self.teacher.answer(Question(
                self.buffer, query.starts_1, query.starts_2, segment, self.sessions + 1, frame, mean_return,
                episode_length))
            self.store.add(starts_1[labels.kept], starts_2[labels.kept], labels.targets)
            if self.ssl is not None:  # SURF's unlabelled pairs: μ per query, uniform from the query buffer
                pool = candidate_pool(ctx, 2 * self.ssl.ratio * num_queries)
                half = len(pool) // 2
                self.ssl.unlabeled.add(pool[:half], pool[half:], np.full(half, np.nan, np.float32))
            self.labels_total += num_queries  # a skipped query still costs the teacher's attention

        with self.timer.phase("sampling"):
            chosen = np.concatenate([starts_1, starts_2])
            query_ll = policy_loglik(self.agent, self.buffer, chosen, segment, step).mean()
            uniform_ll = policy_loglik(self.agent, self.buffer, uniform_draw, segment, step).mean()

        q_max = self.cer.q_max if self.cer is not None else float("nan")
        threshold = self.cer.threshold if self.cer is not None else float("nan")
        reset = self.cer is not None and self.sessions > 0 and self.cer.check()
        retrain_first = reset and self.cer_order == "train_reset_retrain"
        if reset and not retrain_first:  # the paper's order: reset, then the session's one training
            with self.timer.phase("reset"):
                self._reset()
        training, train_s, relabel_s = self._train_and_relabel()
        retraining = None
        if retrain_first:  # the official order: the session trains as ever, then reset and train again
            with self.timer.phase("reset"):
                self._reset()
            retraining, again_s, relabel_again_s = self._train_and_relabel()
            train_s, relabel_s = train_s + again_s, relabel_s + relabel_again_s
        self.buffer.commit()
        self.sessions += 1
        self.last_session_frame = frame
        return {"frame": frame, "session": self.sessions, "labels_total": self.labels_total,
                "labels_session": len(labels.kept), "skipped": len(labels.skipped), "sampler": sampler,
                "query_loglik": float(query_ll), "uniform_loglik": float(uniform_ll),
                "reward_acc": training.accuracy, "reward_epochs": training.epochs,
                "q_max": q_max, "threshold": threshold, "reset": int(reset), "replay_ratio": self.replay_ratio(),
                "reward_train_s": train_s, "relabel_s": relabel_s,
                "pseudo_label_share": training.pseudo_label_share,
                "retrain_acc": retraining.accuracy if retraining else float("nan"),
                "retrain_epochs": retraining.epochs if retraining else 0, **self._teacher_stats()}

    def _teacher_stats(self) -> dict[str, Any]:
        """The teacher's own columns of this session's row (TEACHER_FIELDS), NaN where it gives none."""
        stats = getattr(self.teacher, "session_stats", None)
        given = stats() if callable(stats) else {}
        return {name: given.get(name, float("nan")) for name in TEACHER_FIELDS}

    def _train_and_relabel(self) -> tuple[RewardTraining, float, float]:
        """Train the reward model on the store, relabel the buffer; and the seconds each took."""
        rw = self.rw
        with self.timer.phase("reward_train"):
            training = self.learner.train(self.ensemble, self.store, self.buffer, self.rng, self.ssl,
                                          lambda done, acc: self.timer.detail(
                                              f"epoch {done} of {rw.epochs}, accuracy {acc:.2f}"))
        with self.timer.phase("relabel"):
            relabel(self.ensemble, self.buffer)
        return training, self.timer.last["reward_train"], self.timer.last["relabel"]

    def _reset(self) -> None:
        """The reset rule's reset of the reward heads and the critic (CER's: what `cer.scope` says)."""
        self.cer.reset_reward(self.ensemble)
        self.cer.reset_critic(self.agent)

    def scaled_return(self, obs: np.ndarray, action: np.ndarray, env: Any) -> float:
        """R̂ of an episode on the true reward's scale: tanh outputs mapped from [-1, 1] to [0, max step reward]."""
        predicted = self.ensemble.predict(obs, action)
        return float(((predicted + 1.0) / 2.0 * env.max_step_reward).sum())

    def finish_episode(self) -> None:
        """Predict the rewards of every step stored since the last commit (the episode just ended, and the
        steps of one a resume could not continue) in one batched pass, then let updates sample them."""
        with self.timer.phase("reward_inference"):
            relabel(self.ensemble, self.buffer, start=max(self.buffer.committed - 1, 0))
        self.buffer.commit()

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Everything between sessions, the parts' own states included (None: a part that keeps none)."""
        return {"ensemble": self.ensemble.state_dict(), "store": self.store.state_dict(),
                "unlabeled": self.ssl.unlabeled.state_dict() if self.ssl is not None else None,
                "cer": self.cer.state_dict() if self.cer is not None else None,
                "sampler": state_of(self.query_sampler), "learner": state_of(self.learner),
                "teacher": self.teacher.state_dict(), "rng": self.rng.bit_generator.state,
                "sessions": self.sessions, "labels_total": self.labels_total,
                "last_session_frame": self.last_session_frame, "pretrained": self.trained_on_dataset}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """A checkpoint's state (a part's None: it keeps its own state)."""
        self.ensemble.load_state_dict(state["ensemble"])
        self.store.load_state_dict(state["store"])
        if self.ssl is not None and state["unlabeled"] is not None:
            self.ssl.unlabeled.load_state_dict(state["unlabeled"])
        if self.cer is not None:
            restore(self.cer, state["cer"])
        restore(self.query_sampler, state["sampler"])
        restore(self.learner, state["learner"])
        self.teacher.load_state_dict(state["teacher"])
        self.rng.bit_generator.state = state["rng"]
        self.sessions, self.labels_total = state["sessions"], state["labels_total"]
        self.last_session_frame = state["last_session_frame"]
        self.trained_on_dataset = state["pretrained"]
