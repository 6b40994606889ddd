"""Several people per pair: the aggregate a pair trains on, κ against tables computed by hand, and a label store
of the first schema (one answer per pair) migrated in place as it opens."""
import math
import sqlite3
from types import SimpleNamespace

import numpy as np
import pytest
from label_helpers import old_store

from drq_pref.human import label_db
from drq_pref.human.agreement import (CATEGORIES, STAT_FIELDS, aggregate, cohen_kappa, finite, fleiss_kappa,
                                      session_agreement)
from drq_pref.human.label_db import Answer, LabelDB, Rejected

# the store as the first version wrote it (labels.pair_id its primary key: one answer per pair)
@pytest.mark.parametrize("choices, expected", [
    (["left"], "left"),
    (["left", "left", "right"], "left"),
    (["left", "right"], "equal"),  # a split is a tie: equal, target 0.5
    (["left", "equal"], "equal"),
    (["left", "right", "equal"], "equal"),
    (["right", "skip"], "right"),  # a skip is no vote
    (["left", "left", "right", "right", "skip"], "equal"),
    (["skip", "skip"], "skip"),  # all skips: the pair is left out
    ([], "skip"),
])
def test_a_pair_trains_on_its_majority_a_tie_is_equal_and_skips_do_not_vote(choices, expected):
    assert aggregate(choices) == expected


def test_cohen_kappa_matches_a_table_computed_by_hand():
    """12 pairs both answered; rows: A's answer, columns: B's (left, right, equal):

            L  R  E | A
        L   4  1  1 |  6        p_o = (4 + 3 + 2) / 12 = 9/12
        R   0  3  0 |  3        p_e = (6·5 + 3·4 + 3·3) / 144 = 51/144
        E   1  0  2 |  3        κ = (108 − 51) / (144 − 51) = 57/93 = 19/31
        B   5  4  3 | 12

    and two more pairs that one of them skipped, which do not count."""
    table = {("left", "left"): 4, ("left", "right"): 1, ("left", "equal"): 1, ("right", "right"): 3,
             ("equal", "left"): 1, ("equal", "equal"): 2}
    pairs = [cell for cell, n in table.items() for _ in range(n)] + [("skip", "left"), ("right", "skip")]
    a, b = zip(*pairs)
    assert cohen_kappa(a, b) == pytest.approx(19 / 31)
    assert cohen_kappa(b, a) == pytest.approx(19 / 31)  # symmetric
    assert cohen_kappa(["left", "right"], ["left", "right"]) == pytest.approx(1.0)
    assert cohen_kappa(["left", "right"], ["right", "left"]) == pytest.approx(-1.0)


def test_fleiss_kappa_matches_fleiss_1971_and_a_table_with_skips():
    """Fleiss (1971)'s worked example as Wikipedia gives it (10 subjects, 14 raters, 5 categories): P̄ = 0.378,
    P_e = 0.213, κ = 0.210; and a small one with varying n (skips): three pairs, answers (L, L), (R, R), (E, L):
    P_i = 1, 1, 0 → P̄ = 2/3; p = (3/6, 2/6, 1/6) → P_e = 14/36; κ = (2/3 − 7/18) / (1 − 7/18) = 5/11. A fourth
    pair with one non-skip answer is dropped."""
    wikipedia = np.array([[0, 0, 0, 0, 14], [0, 2, 6, 4, 2], [0, 0, 3, 5, 6], [0, 3, 9, 2, 0], [2, 2, 8, 1, 1],
                          [7, 7, 0, 0, 0], [3, 2, 6, 3, 0], [2, 5, 3, 2, 2], [6, 5, 2, 1, 0], [0, 2, 2, 3, 7]])
    assert fleiss_kappa(wikipedia) == pytest.approx(0.20993, abs=1e-5)
    assert fleiss_kappa(np.array([[2, 0, 0], [0, 2, 0], [1, 0, 1], [0, 1, 0]])) == pytest.approx(5 / 11)


def test_undefined_agreement_is_nan():
    """Every answer in one category: chance explains all agreement (p_e = 1), κ is undefined; so it is with
    nothing to compare."""
    assert math.isnan(cohen_kappa(["left"] * 3, ["left"] * 3))
    assert math.isnan(cohen_kappa(["skip"], ["left"]))
    assert math.isnan(cohen_kappa([], []))
    assert math.isnan(fleiss_kappa(np.array([[2, 0, 0], [3, 0, 0]])))
    assert math.isnan(fleiss_kappa(np.array([[1, 0, 0]])))  # one answer a pair: nothing to agree on
    stats = session_agreement({0: [Answer("ana", "left", 1.0)]}, {}, 1)
    assert all(math.isnan(stats[k]) for k in ("cohen_kappa", "fleiss_kappa", "majority_agreement",
                                               "oracle_agreement"))
    assert finite(stats)["fleiss_kappa"] is None and stats["annotators"] == 1


def test_a_session_by_hand_per_session_and_per_annotator():
    """Three people, four pairs (k = 3), the oracle's choices beside them:

        pair  ana    ben    cy     majority  oracle
        0     left   left   right  left      left
        1     right  right  right  right     left
        2     equal  left   skip   equal     right
        3     skip   skip   skip   skip      right

    Cohen: ana–ben over 0, 1, 2: p_o = 2/3; ana (L, R, E), ben (L, R, L): p_e = (1·2 + 1·1 + 1·0)/9 = 1/3 → 1/2.
    ana–cy over 0, 1: p_o = 1/2; ana (L, R), cy (R, R): p_e = (1·0 + 1·2)/4 = 1/2 → κ = 0. ben–cy over 0, 1: the
    same, 0. Mean 1/6.
    Fleiss over 0, 1, 2 (n = 3, 3, 2): P_i = (2·1)/(3·2) = 1/3, 1, 0 → P̄ = 4/9; counts L 3, R 4, E 1 of 8
    → P_e = (9 + 16 + 1)/64 = 26/64; κ = (4/9 − 26/64) / (1 − 26/64) = (22/576) / (38/64) = 11/171.
    With the majority (pairs with ≥ 2 votes): ana 3/3, ben 2/3, cy 1/2; pooled 6/8.
    With the oracle: majorities 0, 1, 2 → 1/3; ana: L✓ R✗ E✗ → 1/3; ben: L✓ R✗ L✗ → 1/3; cy: R✗ R✗ → 0."""
    rows = {0: ("left", "left", "right"), 1: ("right", "right", "right"), 2: ("equal", "left", "skip"),
            3: ("skip", "skip", "skip")}
    labels = {p: [Answer(who, c, float(i)) for i, (who, c) in enumerate(zip(("ana", "ben", "cy"), cs))]
              for p, cs in rows.items()}
    oracle = {0: "left", 1: "left", 2: "right", 3: "right"}
    stats = session_agreement(labels, oracle, 3)
    assert stats["annotators"] == 3 and stats["labels_per_pair"] == 3 and stats["labels"] == 12
    assert stats["cohen_kappa"] == pytest.approx(1 / 6)
    assert stats["fleiss_kappa"] == pytest.approx(11 / 171)
    assert stats["majority_agreement"] == pytest.approx(6 / 8)
    assert stats["oracle_agreement"] == pytest.approx(1 / 3)
    pairwise = {tuple(e["annotators"]): (e["pairs"], e["kappa"]) for e in stats["pairwise"]}
    assert pairwise[("ana", "ben")] == (3, pytest.approx(0.5))
    assert pairwise[("ana", "cy")] == (2, pytest.approx(0.0)) and pairwise[("ben", "cy")] == (2, pytest.approx(0.0))
    per = stats["per_annotator"]
    assert [per[w]["majority_agreement"] for w in ("ana", "ben", "cy")] == pytest.approx([1, 2 / 3, 1 / 2])
    assert [per[w]["oracle_agreement"] for w in ("ana", "ben", "cy")] == pytest.approx([1 / 3, 1 / 3, 0])
    assert [per[w]["skips"] for w in ("ana", "ben", "cy")] == [1, 1, 2]
    assert per["ana"]["cohen_kappa"] == pytest.approx(0.25)  # mean of 1/2 and 0
    assert math.isnan(session_agreement(labels, None, 3)["oracle_agreement"])  # no true reward


def test_the_oracle_is_b_prefs_and_a_task_without_reward_has_none():
    """The human teacher's oracle choices are ScriptedTeacher.preset('oracle')'s labels on the same segments:
    the higher true return, left on a tie; all-zero true rewards mean the task has no reward to agree with."""
    from drq_pref.human.teacher import HumanTeacher

    rewards = np.array([0, 1, 1, 0, 0, 2, 0, 0, 1, 1], np.float32)

    class Buffer:
        def __init__(self, r):
            self.r = r

        def window(self, starts, length, field):
            assert field == "true_reward"
            return (self.r[np.asarray(starts)[:, None] + np.arange(length)],)

    question = SimpleNamespace(buffer=Buffer(rewards), segment=2)
    # windows: 0→(0,1)=1, 3→(0,0)=0, 4→(0,2)=2, 6→(0,0)=0, 8→(1,1)=2
    assert HumanTeacher.oracle_choices(question, [0, 3, 4, 8, 3], [3, 0, 8, 4, 6]) == [
        "left", "right", "left", "left", "left"]
    assert HumanTeacher.oracle_choices(SimpleNamespace(buffer=Buffer(np.zeros(10)), segment=2), [0], [3]) is None


def test_a_scripted_teachers_rows_carry_nan_agreement_and_a_humans_its_stats():
    from drq_pref.preference.feedback import FEEDBACK_FIELDS, TEACHER_FIELDS, Feedback

    assert FEEDBACK_FIELDS[-len(TEACHER_FIELDS):] == TEACHER_FIELDS == STAT_FIELDS  # appended at the end
    feedback = Feedback.__new__(Feedback)
    feedback.teacher = SimpleNamespace()
    assert all(math.isnan(v) for v in feedback._teacher_stats().values())
    feedback.teacher = SimpleNamespace(session_stats=lambda: {"annotators": 2, "fleiss_kappa": 0.5, "other": 1})
    row = feedback._teacher_stats()
    assert set(row) == set(TEACHER_FIELDS) and row["annotators"] == 2 and row["fleiss_kappa"] == 0.5


def dump(path, query):
    with sqlite3.connect(path) as db:
        return db.execute(query).fetchall()


def test_an_old_store_is_migrated_in_place_losslessly(tmp_path):
    path = tmp_path / "labels.sqlite"
    old_store(path)
    before = dump(path, "SELECT pair_id, annotator, choice, submitted FROM labels ORDER BY pair_id")
    db = LabelDB.at(path)
    assert db.meta()["schema_version"] == str(label_db.SCHEMA_VERSION) and db.meta()["task"] == "cartpole_balance"
    assert dump(path, "SELECT pair_id, annotator, choice, submitted FROM labels ORDER BY pair_id") == before
    assert [r[1] for r in dump(path, "PRAGMA table_info(labels)")] == ["pair_id", "annotator", "choice", "submitted"]
    assert dump(path, "SELECT session, frame, opened, closed, labels_per_pair FROM sessions") == [
        (1, 1000, 10.0, 20.0, 1), (2, 2000, 30.0, None, 1)]
    assert db.answers(1) == {0: "left", 1: "skip"} and db.answers(2) == {0: "equal"}
    assert [(p.id, p.clip_1) for p in db.pairs(2)] == [(3, "c1"), (4, "d1")] and db.oracle() == {}
    assert db.labels(1)[1][0] == [Answer("ana", "left", 11.5)]
    assert [(pair.idx, needed) for pair, needed in db.open_pairs("ben")] == [(1, 1)]
    with pytest.raises(Rejected, match="already labelled"):  # k = 1 as before: one answer a pair
        db.submit(3, "left", "ben")
    db.submit(4, "right", "ben")
    assert LabelDB.at(path).answers(2) == {0: "equal", 1: "right"}  # opened again: nothing migrates twice
    assert dump(path, "SELECT COUNT(*) FROM labels") == [(4,)]


def test_a_migration_that_fails_half_way_leaves_the_old_store_whole(tmp_path, monkeypatch):
    path = tmp_path / "labels.sqlite"
    old_store(path)
    tables = dump(path, "SELECT sql FROM sqlite_master ORDER BY name")
    monkeypatch.setattr(label_db, "MIGRATE_1", (*label_db.MIGRATE_1[:4], "SELECT no_such_column FROM labels_v2"))
    with pytest.raises(sqlite3.OperationalError):
        LabelDB.at(path)
    assert dump(path, "SELECT sql FROM sqlite_master ORDER BY name") == tables  # no column, no table added
    assert dump(path, "SELECT COUNT(*) FROM labels") == [(3,)]
    monkeypatch.undo()
    assert LabelDB.at(path).answers(1) == {0: "left", 1: "skip"}  # and it migrates once the fault is gone


def test_k_answers_per_pair_one_per_annotator_and_read_only_reading(tmp_path):
    db = LabelDB.at(tmp_path / "labels.sqlite")
    db.publish(1, 1000, [(0, 10, "a1", "a2"), (5, 20, "b1", "b2")], labels_per_pair=2, oracle=["left", "right"])
    assert db.meta()["labels_per_pair"] == "2" and db.labels_per_pair(1) == 2
    first, second = (p.id for p in db.pairs(1))
    db.submit(first, "left", "ana")
    with pytest.raises(Rejected, match="already labelled by ana") as dup:
        db.submit(first, "right", " ana ")
    assert dup.value.status == 409
    assert db.answers(1) == {}  # one of two answers: not labelled yet
    db.submit(first, "right", "ben")
    with pytest.raises(Rejected, match="already labelled"):
        db.submit(first, "left", "cy")  # its two answers are in
    assert db.answers(1) == {0: "equal"}
    assert [p.idx for p, _ in db.open_pairs("ana")] == [1] and [p.idx for p, _ in db.open_pairs()] == [1]
    progress = db.progress()["sessions"][0]
    assert (progress["answered"], progress["labels"], progress["annotators"]) == (1, 2, 2)
    labels, oracle, pairs = label_db.read_store(db.folder, db.name)
    assert [a.annotator for a in labels[1, 0]] == ["ana", "ben"] and oracle == {(1, 0): "left", (1, 1): "right"}
    assert [(p.session, p.idx) for p in pairs] == [(1, 0), (1, 1)]


def kappas_by_definition(labels):
    """Cohen's κ of every two annotators, written out as the module's docstring defines it, one two at a time:
    (name, name) -> (pairs both answered without a skip, κ)."""
    answers = {pair: {a.annotator: a.choice for a in given} for pair, given in labels.items()}
    names = sorted({name for given in answers.values() for name in given})
    kappas = {}
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            both = [(g[a], g[b]) for g in answers.values() if a in g and b in g and "skip" not in (g[a], g[b])]
            if both:
                n = len(both)
                p_o = sum(x == y for x, y in both) / n
                p_e = sum(sum(x == c for x, _ in both) * sum(y == c for _, y in both) for c in CATEGORIES) / n ** 2
                kappas[a, b] = n, (p_o - p_e) / (1 - p_e) if p_e < 1 - 1e-12 else math.nan
    return names, kappas


def mean_defined(values):
    values = [v for v in values if not math.isnan(v)]
    return sum(values) / len(values) if values else math.nan


def test_agreement_equals_its_definition_pair_by_pair_on_random_sessions():
    """The counts-per-pair computation against κ written out for every two annotators (and each annotator's
    shares against their own answers), on 300 random sessions of up to 7 people, skips, and some pairs no one or
    one person answered."""
    rng = np.random.default_rng(0)
    for _ in range(300):
        people = [f"p{i}" for i in range(rng.integers(1, 8))]
        labels = {pair: [Answer(who, str(rng.choice(["left", "right", "equal", "skip"], p=[.4, .3, .2, .1])), 0.0)
                         for who in rng.permutation(people)[:rng.integers(0, len(people) + 1)]]
                  for pair in range(rng.integers(0, 12))}
        oracle = {pair: str(rng.choice(["left", "right"])) for pair in labels if rng.random() < 0.7}
        stats = session_agreement(labels, oracle, 3)
        names, kappas = kappas_by_definition(labels)
        got = {tuple(e["annotators"]): (e["pairs"], e["kappa"]) for e in stats["pairwise"]}
        assert list(got) == list(kappas)  # every two who share a pair, in the order of their names
        for key, (n, kappa) in kappas.items():
            assert got[key][0] == n and got[key][1] == pytest.approx(kappa, rel=1e-9, abs=1e-12, nan_ok=True)
        assert stats["cohen_kappa"] == pytest.approx(mean_defined(k for _, k in kappas.values()), nan_ok=True)
        assert list(stats["per_annotator"]) == names
        for name, mine in stats["per_annotator"].items():
            assert mine["cohen_kappa"] == pytest.approx(
                mean_defined(k for key, (_, k) in kappas.items() if name in key), nan_ok=True)
            given = {p: a.choice for p, answers in labels.items() for a in answers if a.annotator == name}
            judged = {p: c for p, c in given.items() if c != "skip"}
            contested = [p for p in judged if sum(a.choice != "skip" for a in labels[p]) >= 2]
            checked = [p for p in judged if p in oracle]
            assert (mine["labels"], mine["skips"]) == (len(given), len(given) - len(judged))
            assert mine["majority_agreement"] == pytest.approx(
                sum(judged[p] == aggregate(a.choice for a in labels[p]) for p in contested) / len(contested)
                if contested else math.nan, nan_ok=True)
            assert mine["oracle_agreement"] == pytest.approx(
                sum(judged[p] == oracle[p] for p in checked) / len(checked) if checked else math.nan, nan_ok=True)


def test_3000_names_on_one_pair_take_one_pass_in_bounded_memory():
    """A stranger's store of 3,000 annotators on one pair (a κ for each of their 4.5 M twos held 1.4 GB for a
    minute): the per-pair counts give Fleiss' κ and each one's shares; Cohen's κ stops at COHEN_NAMES people,
    whose every two still get theirs."""
    import tracemalloc

    labels = {0: [Answer(f"n{i:04d}", CATEGORIES[i % 3], float(i)) for i in range(3000)]}
    tracemalloc.start()
    try:
        stats = session_agreement(labels, {0: "left"}, 3000)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20e6, peak  # the answers themselves, a few MB
    assert stats["pairwise"] == [] and math.isnan(stats["cohen_kappa"]) and stats["annotators"] == 3000
    p_bar, p_e = 3 * 1000 * 999 / (3000 * 2999), 1 / 3  # 1,000 answers in each category
    assert stats["fleiss_kappa"] == pytest.approx((p_bar - p_e) / (1 - p_e))
    assert stats["majority_agreement"] == pytest.approx(1 / 3)  # a three-way tie is equal
    assert [stats["per_annotator"][f"n{i:04d}"]["oracle_agreement"] for i in range(3)] == [1, 0, 0]
    from drq_pref.human.agreement import COHEN_NAMES

    for people, twos in ((COHEN_NAMES, COHEN_NAMES * (COHEN_NAMES - 1) // 2), (COHEN_NAMES + 1, 0)):
        stats = session_agreement({0: [Answer(f"n{i:03d}", CATEGORIES[i % 3], 0.0) for i in range(people)]})
        assert len(stats["pairwise"]) == twos and math.isnan(stats["cohen_kappa"]) == (twos == 0)
