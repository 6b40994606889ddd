"""One pair's target from several people's answers, and how far the people agree (numpy only).

Aggregation (what the reward model trains on, `aggregate`):

- A skip is no vote: it says "I cannot tell", not "they are equal".
- The choice with the most votes among left / right / equal wins; a tie between the top choices (left against
  right, left against equal, all three) is `equal`, target 0.5: people who split have not said which is better.
- A pair whose answers are all skips is skipped: left out of training, as a skipping teacher's pair is.
- A pair counts as labelled once it has k answers, skips included (k = `teacher.human.labels_per_pair`): a skip
  is an annotator's answer, and waiting for a k-th vote that may never come would stall the run.

Agreement (categories left, right, equal; skips never count):

- Cohen's κ of two annotators, over the pairs both answered (neither skipped): (p_o − p_e) / (1 − p_e), p_o the
  share of those pairs they answered alike, p_e = Σ_c p_1(c) p_2(c) from each one's own shares. A session's
  `cohen_kappa` is the mean over the annotator pairs whose κ is defined.
- Fleiss' κ over the pairs with at least two non-skip answers: P̄ − P_e over 1 − P_e, with P_i = Σ_c n_ic (n_ic − 1)
  / (n_i (n_i − 1)), P̄ their mean and P_e = Σ_c p_c², p_c the share of all those answers in c. With the same n_i
  everywhere this is Fleiss (1971); skips make n_i vary, and this is its usual generalisation.
- Majority agreement: the share of non-skip answers, on pairs with at least two of them, equal to the pair's
  aggregate (per annotator, and pooled for the session).
- Oracle agreement: the share of pairs with a non-skip aggregate (or, per annotator, of their non-skip answers)
  equal to B-Pref's oracle (the label by true return; it says left or right, never equal), where the task has a
  true reward.

Undefined is NaN, never a number that looks like one: κ when p_e = 1 (every answer in one and the same category,
so chance already explains all agreement) or when nothing was compared; an agreement share over no answers.
"""
from __future__ import annotations

import itertools
import math
from collections import Counter
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

CATEGORIES = ("left", "right", "equal")
SKIP = "skip"
NAN = float("nan")
# a session row's agreement columns (feedback.csv), in order
STAT_FIELDS = ("annotators", "labels_per_pair", "cohen_kappa", "fleiss_kappa", "majority_agreement",
               "oracle_agreement")


def aggregate(choices: Iterable[str]) -> str:
    """The pair's choice from its answers: the majority of non-skip votes, a tie `equal`, all skips `skip`."""
    votes = Counter(c for c in choices if c != SKIP)
    if not votes:
        return SKIP
    top = max(votes.values())
    winners = [c for c in CATEGORIES if votes[c] == top]
    return winners[0] if len(winners) == 1 else "equal"


def _kappa(p_o: float, p_e: float) -> float:
    return NAN if p_e >= 1.0 - 1e-12 else (p_o - p_e) / (1.0 - p_e)


def cohen_kappa(first: Sequence[str], second: Sequence[str]) -> float:
    """κ of two annotators' answers to the same pairs, position by position; a pair either skipped is dropped."""
    kept = [(a, b) for a, b in zip(first, second, strict=True) if a != SKIP and b != SKIP]
    if not kept:
        return NAN
    table = np.zeros((len(CATEGORIES), len(CATEGORIES)))
    for a, b in kept:
        table[CATEGORIES.index(a), CATEGORIES.index(b)] += 1
    table /= table.sum()
    return _kappa(float(np.trace(table)), float(table.sum(1) @ table.sum(0)))


def fleiss_kappa(counts: np.ndarray) -> float:
    """κ of a (pairs, categories) table of answer counts; rows with fewer than two answers are dropped."""
    counts = np.asarray(counts, np.float64)
    counts = counts[counts.sum(1) >= 2]
    if len(counts) == 0:
        return NAN
    n = counts.sum(1)
    p_bar = float(np.mean((counts * (counts - 1)).sum(1) / (n * (n - 1))))
    shares = counts.sum(0) / counts.sum()
    return _kappa(p_bar, float(shares @ shares))


def _share(hits: int, total: int) -> float:
    return hits / total if total else NAN


def session_agreement(labels: Mapping[int, Sequence[Any]], oracle: Mapping[int, str] | None = None,
                      labels_per_pair: int = 1) -> dict[str, Any]:
    """Everything above for one session. `labels`: pair -> its answers, each with `.annotator` and `.choice`
    (`label_db.Answer`); `oracle`: pair -> the oracle's choice, empty or None where the task has no true reward.

    Returns STAT_FIELDS (a session row's columns) and `labels`, `per_annotator` (name -> labels, skips,
    majority_agreement, oracle_agreement, cohen_kappa: mean of that annotator's defined pairwise κ) and
    `pairwise` (one entry per two annotators who share a non-skip pair: their κ and how many pairs)."""
    oracle = oracle or {}
    by_pair = {pair: {a.annotator: a.choice for a in answers} for pair, answers in labels.items()}
    names = sorted({name for answers in by_pair.values() for name in answers})
    agg = {pair: aggregate(answers.values()) for pair, answers in by_pair.items()}
    voted = {pair: [c for c in answers.values() if c != SKIP] for pair, answers in by_pair.items()}
    table = np.array([[votes.count(c) for c in CATEGORIES] for votes in voted.values()]).reshape(-1, len(CATEGORIES))

    pairwise, kappas_of = [], {name: [] for name in names}
    for a, b in itertools.combinations(names, 2):
        shared = [p for p, answers in by_pair.items() if a in answers and b in answers
                  and SKIP not in (answers[a], answers[b])]
        if not shared:
            continue
        kappa = cohen_kappa([by_pair[p][a] for p in shared], [by_pair[p][b] for p in shared])
        pairwise.append({"annotators": [a, b], "pairs": len(shared), "kappa": kappa})
        if not math.isnan(kappa):
            kappas_of[a].append(kappa)
            kappas_of[b].append(kappa)

    per_annotator, pooled = {}, [0, 0]
    for name in names:
        mine = {p: answers[name] for p, answers in by_pair.items() if name in answers}
        judged = {p: c for p, c in mine.items() if c != SKIP}
        contested = [p for p in judged if len(voted[p]) >= 2]
        agree = sum(judged[p] == agg[p] for p in contested)
        pooled[0], pooled[1] = pooled[0] + agree, pooled[1] + len(contested)
        checked = [p for p in judged if p in oracle]
        per_annotator[name] = {"labels": len(mine), "skips": len(mine) - len(judged),
                               "majority_agreement": _share(agree, len(contested)),
                               "oracle_agreement": _share(sum(judged[p] == oracle[p] for p in checked), len(checked)),
                               "cohen_kappa": float(np.mean(kappas_of[name])) if kappas_of[name] else NAN}

    defined = [e["kappa"] for e in pairwise if not math.isnan(e["kappa"])]
    decided = [p for p, c in agg.items() if c != SKIP and p in oracle]
    return {"annotators": len(names), "labels_per_pair": labels_per_pair,
            "cohen_kappa": float(np.mean(defined)) if defined else NAN,
            "fleiss_kappa": fleiss_kappa(table),
            "majority_agreement": _share(*pooled),
            "oracle_agreement": _share(sum(agg[p] == oracle[p] for p in decided), len(decided)) if oracle else NAN,
            "labels": sum(len(answers) for answers in by_pair.values()),
            "per_annotator": per_annotator, "pairwise": pairwise}


def finite(value: Any) -> Any:
    """NaN as None, all the way down: JSON has no NaN, and a browser's JSON.parse refuses it."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value
