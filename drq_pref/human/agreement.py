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
  `cohen_kappa` is the mean over the annotator pairs whose κ is defined. There is one κ for every two people, so
  it is given for at most COHEN_NAMES annotators (100: 4,950 of them); past that it is NaN and `pairwise` empty,
  and Fleiss' κ, from each pair's counts, speaks for them all (3,000 names on one pair made 4.5 M κ's).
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
COHEN_NAMES = 100  # pairwise κ for up to this many annotators a session (a lab's few; a crowd gets Fleiss' alone)
_BLOCK = 1024  # pairs whose answers are tabulated at once: COHEN_NAMES × 3 × 8 bytes each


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
    return _table_kappa(table)


def _table_kappa(table: np.ndarray) -> float:
    """Cohen's κ of two annotators' table of counts (rows the first one's choice, columns the second's)."""
    table = table / table.sum()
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
    `pairwise` (one entry per two annotators who share a non-skip pair: their κ and how many pairs). One pass
    over the answers, whatever their number per pair, and κ's from one table per two annotators."""
    oracle = oracle or {}
    by_pair = {pair: {a.annotator: a.choice for a in answers} for pair, answers in labels.items()}
    names = sorted({name for answers in by_pair.values() for name in answers})
    agg = {pair: aggregate(answers.values()) for pair, answers in by_pair.items()}
    voted = {pair: [c for c in answers.values() if c != SKIP] for pair, answers in by_pair.items()}
    table = np.array([[votes.count(c) for c in CATEGORIES] for votes in voted.values()]).reshape(-1, len(CATEGORIES))

    counts = {name: [0, 0, 0, 0, 0, 0] for name in names}  # labels, skips, contested, agree, checked, oracle hits
    for pair, answers in by_pair.items():
        contested = len(voted[pair]) >= 2
        for name, choice in answers.items():
            mine = counts[name]
            mine[0] += 1
            if choice == SKIP:
                mine[1] += 1
                continue
            mine[2] += contested
            mine[3] += contested and choice == agg[pair]
            if pair in oracle:
                mine[4] += 1
                mine[5] += choice == oracle[pair]

    pairwise = _pairwise(by_pair, names) if len(names) <= COHEN_NAMES else []
    kappas_of: dict[str, list[float]] = {name: [] for name in names}
    for entry in pairwise:
        if not math.isnan(entry["kappa"]):
            for name in entry["annotators"]:
                kappas_of[name].append(entry["kappa"])
    per_annotator = {name: {"labels": n, "skips": skips, "majority_agreement": _share(agree, contested),
                            "oracle_agreement": _share(hits, checked),
                            "cohen_kappa": float(np.mean(kappas_of[name])) if kappas_of[name] else NAN}
                     for name, (n, skips, contested, agree, checked, hits) in counts.items()}

    defined = [e["kappa"] for e in pairwise if not math.isnan(e["kappa"])]
    decided = [p for p, c in agg.items() if c != SKIP and p in oracle]
    pooled = (sum(c[3] for c in counts.values()), sum(c[2] for c in counts.values()))
    return {"annotators": len(names), "labels_per_pair": labels_per_pair,
            "cohen_kappa": float(np.mean(defined)) if defined else NAN,
            "fleiss_kappa": fleiss_kappa(table),
            "majority_agreement": _share(*pooled),
            "oracle_agreement": _share(sum(agg[p] == oracle[p] for p in decided), len(decided)) if oracle else NAN,
            "labels": sum(len(answers) for answers in by_pair.values()),
            "per_annotator": per_annotator, "pairwise": pairwise}


def _pairwise(by_pair: Mapping[Any, Mapping[str, str]], names: list[str]) -> list[dict[str, Any]]:
    """Cohen's κ of every two of `names` who share a non-skip pair, in the order of their sorted names: each
    two's table of counts is one block of Σ_pairs onehot(pair)ᵀ onehot(pair), onehot(pair) holding who chose what
    on a pair (names × categories), summed a block of pairs at a time."""
    column = {name: i for i, name in enumerate(names)}
    category = {c: i for i, c in enumerate(CATEGORIES)}
    shared = [answers for answers in by_pair.values() if sum(c != SKIP for c in answers.values()) >= 2]
    width = len(CATEGORIES) * len(names)
    tables = np.zeros((width, width))
    for first in range(0, len(shared), _BLOCK):
        onehot = np.zeros((min(_BLOCK, len(shared) - first), width))
        for row, answers in enumerate(shared[first:first + _BLOCK]):
            for name, choice in answers.items():
                if choice != SKIP:
                    onehot[row, category[choice] * len(names) + column[name]] = 1.0
        tables += onehot.T @ onehot
    tables = tables.reshape(len(CATEGORIES), len(names), len(CATEGORIES), len(names))  # (c, a, d, b)
    together = tables.sum(axis=(0, 2))
    out = []
    for a, b in zip(*np.nonzero(np.triu(together, 1))):  # row-major: itertools.combinations' order
        table = tables[:, a, :, b]
        out.append({"annotators": [names[a], names[b]], "pairs": int(together[a, b]), "kappa": _table_kappa(table)})
    return out


def finite(value: Any) -> Any:
    """NaN as None, all the way down: JSON has no NaN, and a browser's JSON.parse refuses it."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value
