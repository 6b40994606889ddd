"""`teacher=human`: a feedback session's pairs go to people in a browser, and training waits for their answers.

The session's clips are rendered, its pairs published to the run's label store with k
(`teacher.human.labels_per_pair`) and the oracle's choices, and the trainer polls the store until every pair has
its k answers; a pair's target is their aggregate (drq_pref/human/agreement.py: the majority, a tie equal, all
skips skipped) and skipped pairs are left out, as a skipping teacher's are. A session that was published before
the run stopped is found again on resume: its answers are reused, only the missing ones are waited for. Each
session's agreement (κ, with the majority, with the oracle) goes into its row of feedback.csv (`session_stats`).
With k > 1 every answer needs an annotator's own link (drq_pref/human/service.py); a session that waits while
none is issued says, in one line, how to issue one.
"""
from __future__ import annotations

import json
import sys
import time
from typing import Any, Callable

import numpy as np

from drq_pref.foundations.folder import Folder
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.human.clips import readable_clip, render_clip, write_filmstrip
from drq_pref.human.agreement import NAN, STAT_FIELDS, session_agreement
from drq_pref.human.label_db import LABELS, TARGETS, LabelDB
from drq_pref.human.service import LabelService, announced_url
from drq_pref.foundations.preemption import LabellingStopped
from drq_pref.preference.teachers import Labels, Question, ScriptedTeacher

CHOICE_OF = {target: choice for choice, target in TARGETS.items()}


class HumanTeacher:
    """A `Teacher` (drq_pref.preference.teachers) whose answers come from people: it waits for them, keeps no
    state of its own (the label store is its memory) and closes its label service at the run's end."""

    waits_for_people = True

    def __init__(self, human: Any, run_folder: Folder, run: dict[str, Any], clip_env: Callable[[], Any]):
        """`human`: the teacher.human settings; `run`: what the label store records of the run (task, method,
        segment, max_feedback); `clip_env`: makes the simulator that re-renders clips (at the first session)."""
        self.human, self.clip_env = human, clip_env
        self.labels = run_folder.sub(LABELS, create=True, what="label folder")
        self.clips = self.labels.sub("clips", create=True)
        self.dir = self.labels.path
        self.db = LabelDB(self.labels)
        self.db.set_meta(**run, fps=self.human.fps, criteria=json.dumps(list(self.human.criteria)),
                         labels_per_pair=self.human.labels_per_pair)
        self.service = (LabelService(run_folder.path, self.human.host, self.human.port, self.human.token).start()
                        if self.human.serve else None)
        self.should_stop: Callable[[], bool] = lambda: False
        self._env = None  # made at the first session: a second simulator, only for rendering clips
        self._stats: dict[str, Any] = {name: NAN for name in STAT_FIELDS}

    @property
    def url(self) -> str:
        if self.service is not None:
            return self.service.url
        announced = announced_url(self.labels)
        if announced is not None:
            return announced
        return f"the page of `drq-pref-label {self.dir.parent}` (not started yet)"

    def _render(self, question: Question, start: int, name: str) -> None:
        if self._env is None:
            self._env = self.clip_env()
        frames = render_clip(self._env, question.buffer, int(start), question.segment, self.human.clip_size)
        write_filmstrip(frames, self.clips, name)

    def _clips(self, question: Question) -> list[tuple[int, int, str, str]]:
        pairs = []
        for i, (a, b) in enumerate(zip(question.starts_1, question.starts_2)):
            names = []
            for side, start in ((1, a), (2, b)):
                names.append(f"s{question.session:04d}_{i:03d}_{side}.jpg")
                self._render(question, start, names[-1])
            pairs.append((int(a), int(b), *names))
        self.clips.sync()  # every clip on disk before the session is
        return pairs

    def _repair_clips(self, question: Question, pairs: list[Any]) -> None:
        """A resumed session's clips as published: any missing or damaged one is rendered again."""
        repaired = False
        for pair in pairs:
            for start, name in ((pair.start_1, pair.clip_1), (pair.start_2, pair.clip_2)):
                if not readable_clip(self.clips, name):
                    self._render(question, start, name)
                    repaired = True
        if repaired:
            self.clips.sync()

    @staticmethod
    def oracle_choices(question: Question, starts_1: np.ndarray, starts_2: np.ndarray) -> list[str] | None:
        """What B-Pref's oracle (`ScriptedTeacher.preset("oracle")`) says of each pair: the higher true return,
        left on a tie. None where the task has no true reward (every step of these segments 0)."""
        r1 = question.buffer.window(np.asarray(starts_1, np.int64), question.segment, "true_reward")[0]
        r2 = question.buffer.window(np.asarray(starts_2, np.int64), question.segment, "true_reward")[0]
        if not (np.any(r1) or np.any(r2)):
            return None
        return [CHOICE_OF[float(t)] for t in ScriptedTeacher.preset("oracle").label(r1, r2).targets]

    def _store(self, call: Callable[..., Any], *args: Any) -> Any:
        """A call on the label store, retried a few times (a busy or briefly unavailable database), then one
        line: the session's checkpoint was written as it began, so a resume picks it up again."""
        import sqlite3

        for attempt in range(5):
            try:
                return call(*args)
            except sqlite3.Error as exc:
                if attempt == 4:
                    raise DrqPrefError(f"the label store {self.db.path} failed ({type(exc).__name__}: {exc}); the "
                                       f"checkpoint written as the session began is kept, resume=true continues "
                                       f"from it") from None
                time.sleep(0.2 * (attempt + 1))

    def answer(self, question: Question) -> tuple[np.ndarray, np.ndarray, Labels]:
        session = question.session
        pairs = self._store(self.db.pairs, session)
        if not pairs:  # a new session (a resumed one keeps the pairs it published)
            oracle = self.oracle_choices(question, question.starts_1, question.starts_2)
            pairs = self._store(self.db.publish, session, question.frame, self._clips(question),
                                self.human.labels_per_pair, oracle)
        else:
            self._repair_clips(question, pairs)
            if not self._store(self.db.oracle, session):  # published by an older version, without them
                oracle = self.oracle_choices(question, [p.start_1 for p in pairs], [p.start_2 for p in pairs])
                if oracle is not None:
                    self._store(self.db.set_oracle, session, dict(enumerate(oracle)))
        k = self._store(self.db.labels_per_pair, session)  # the session's own, as it was published
        if k > 1 and not self._store(self.db.annotators):
            print(f"teacher.human.labels_per_pair={k} needs a link per annotator, and no label is accepted until "
                  f"one is issued: drq-pref-label {self.dir.parent} --add-annotator NAME (prints NAME's link; it "
                  f"works while this runs)", file=sys.stderr, flush=True)
        waiting = -1
        while True:
            given = self._store(self.db.labels, session).get(session, {})
            missing = sum(max(k - len(given.get(p.idx, ())), 0) for p in pairs)
            if missing == 0:
                break
            if missing != waiting:
                waiting = missing
                print(f"feedback session {session} (frame {question.frame}): waiting for {waiting} "
                      f"label{'' if waiting == 1 else 's'} at {self.url}", file=sys.stderr, flush=True)
            if self.should_stop():
                raise LabellingStopped
            time.sleep(self.human.poll_seconds)
        self._store(self.db.close_session, session)
        answers = self._store(self.db.answers, session)
        stats = session_agreement(given, self._store(self.db.oracle, session).get(session), k)
        self._stats = {name: stats[name] for name in STAT_FIELDS}
        kept = np.array([p.idx for p in pairs if answers[p.idx] != "skip"], np.int64)
        skipped = np.array([p.idx for p in pairs if answers[p.idx] == "skip"], np.int64)
        targets = np.array([TARGETS[answers[i]] for i in kept], np.float32)
        starts_1 = np.array([p.start_1 for p in pairs], np.int64)
        starts_2 = np.array([p.start_2 for p in pairs], np.int64)
        return starts_1, starts_2, Labels(targets, kept, skipped)

    def session_stats(self) -> dict[str, Any]:
        """The last session's agreement, for its row of feedback.csv (agreement.STAT_FIELDS; NaN: undefined)."""
        return dict(self._stats)

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass

    def close(self) -> None:
        if self.service is not None:
            self.service.stop()
            self.service = None
