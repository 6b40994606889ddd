"""drq-pref-report on synthetic run directories: its numbers against a direct computation, and what it says
of an incomplete sweep."""
import csv
import json
import os

import numpy as np
import pytest
import scipy.stats
import yaml

from drq_pref.cli.report import main as report_main

TASKS = {"walker_walk": "episode_return", "window_open": "success"}
METHODS = ("drqv2", "pebble", "policer")
FRAMES = [0, 5000, 10000]


def final_score(task, method, seed):
    base = {"walker_walk": 500.0, "window_open": 0.5}[task]
    return base * (1 + 0.2 * METHODS.index(method)) + (7.0 if task == "walker_walk" else 0.05) * seed


def write_run(root, task, method, seed, frame=10000):
    run = root / task / method / f"seed_{seed}"
    (run / "checkpoint").mkdir(parents=True)
    cfg = {"task_name": task, "seed": seed, "num_train_frames": 10000, "method": {"name": method},
           "cer": {"enabled": method == "policer"}}
    (run / "run_info.json").write_text(json.dumps({"config": cfg}))
    (run / "checkpoint" / "meta.json").write_text(json.dumps({"frame": frame}))
    metric = TASKS[task]
    with open(run / "eval.csv", "w", newline="") as f:
        w = csv.DictWriter(f, ["frame", "episode_return", "success", "critic_q", "reward_overestimation"])
        w.writeheader()
        for i, fr in enumerate(x for x in FRAMES if x <= frame):
            value = final_score(task, method, seed) * i / (len(FRAMES) - 1)
            w.writerow({"frame": fr, "episode_return": value if metric == "episode_return" else 10 * i,
                        "success": value if metric == "success" else "", "critic_q": 3 * i,
                        "reward_overestimation": 0.1 * i if method != "drqv2" else ""})
    if method != "drqv2":
        with open(run / "feedback.csv", "w", newline="") as f:
            w = csv.DictWriter(f, ["frame", "sampler", "query_loglik", "uniform_loglik", "reset"])
            w.writeheader()
            for k, fr in enumerate([2000, 4000, 6000]):
                w.writerow({"frame": fr, "sampler": "pls" if method == "policer" else "disagreement",
                            "query_loglik": -1.0 - k * 0.1, "uniform_loglik": -1.5 - k * 0.1,
                            "reset": int(method == "policer" and k > 0)})


@pytest.fixture
def sweep(tmp_path):
    root = tmp_path / "sweep"
    for task in TASKS:
        for method in METHODS:
            for seed in (1, 2, 3):
                if (task, method, seed) == ("window_open", "policer", 3):
                    continue  # not started
                write_run(root, task, method, seed, frame=5000 if (task, method, seed) == ("walker_walk", "pebble", 2)
                          else 10000)
    multirun = {"task_name": "walker_walk", "seed": 1, "method": {"name": "drqv2"},
                "hydra": {"overrides": {"task": ["task=walker_walk,window_open", "method=drqv2,pebble,policer",
                                                 "seed=range(1,4)", "num_train_frames=10000"]}}}
    (root / "multirun.yaml").write_text(yaml.safe_dump(multirun))
    # a requeued job's first attempt, set aside: not a run of its own
    write_run(root / "walker_walk" / "drqv2" / "seed_1" / "attempt-before-20261215-100000", "walker_walk", "drqv2", 1,
              frame=0)
    return root


def test_report_numbers_match_a_direct_computation(sweep, capsys):
    report_main([str(sweep), "--reps", "300"])
    out = sweep / "report"
    summary = json.loads((out / "report.json").read_text())
    assert summary["missing"] == [["window_open", "policer", 3]]
    assert summary["unfinished"] == [["walker_walk", "pebble", 2, 5000]]
    assert len(summary["final_scores"]["walker_walk/pebble"]) == 2  # unfinished runs are not at a final score
    assert summary["aggregate_tasks"] == ["walker_walk", "window_open"]
    absent = {("window_open", "policer", 3), ("walker_walk", "pebble", 2)}  # not started; unfinished
    for method in METHODS:
        seeds = [s for s in (1, 2, 3) if all((t, method, s) not in absent for t in TASKS)]  # a full matrix
        base = {t: np.mean([final_score(t, "drqv2", s) for s in (1, 2, 3)]) for t in TASKS}
        matrix = np.array([[final_score(t, method, s) / base[t] for t in TASKS] for s in seeds])
        # rliable (and the paper): IQM over all runs and tasks, median of the per-task means
        direct = {"IQM": scipy.stats.trim_mean(matrix, 0.25, axis=None), "Median": np.median(matrix.mean(0)),
                  "Mean": matrix.mean(), "Optimality gap": 1 - np.minimum(matrix, 1).mean()}
        for name, value in direct.items():
            point, low, high = summary["aggregates"][method][name]
            assert point == pytest.approx(value, abs=1e-9), (method, name)
            assert low <= point + 1e-12 and point <= high + 1e-12
    text = (out / "report.md").read_text()
    assert "not started: window_open / policer / seed 3" in text
    assert "unfinished: walker_walk / pebble / seed 2 at frame 5000 of 10000" in text
    for png in ("learning_curves", "critic_and_overestimation", "query_loglik", "resets", "aggregates"):
        assert (out / f"{png}.png").read_bytes()[:4] == b"\x89PNG" and f"({png}.png)" in text


def test_report_of_nothing_is_one_line(tmp_path, capsys):
    for target in (tmp_path / "absent", tmp_path):
        with pytest.raises(SystemExit) as exit_info:
            report_main([str(target)])
        assert exit_info.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("drq-pref-report: error:")


def test_a_run_whose_eval_log_was_cut_short_is_not_scored(sweep, capsys):
    """Checkpoint at its budget, eval.csv ending earlier: listed as unfinished with why, never scored."""
    cut = sweep / "walker_walk" / "drqv2" / "seed_3" / "eval.csv"
    cut.write_text("".join(cut.read_text().splitlines(keepends=True)[:-2]))
    report_main([str(sweep), "--reps", "50"])
    summary = json.loads((sweep / "report" / "report.json").read_text())
    assert ["walker_walk", "drqv2", 3, 10000] in summary["unfinished"]
    assert len(summary["final_scores"]["walker_walk/drqv2"]) == 2
    assert "seed 3 checkpoint at frame 10000 but eval.csv ends at" in (sweep / "report" / "report.md").read_text()


@pytest.mark.parametrize("damage", ["multirun", "out"])
def test_a_malformed_sweep_file_or_an_unwritable_out_is_one_line(sweep, capsys, damage):
    args = [str(sweep), "--reps", "50"]
    if damage == "multirun":
        (sweep / "multirun.yaml").write_text("hydra: [unclosed\n")
    else:
        args += ["--out", "/proc/drq_pref_report"]
    with pytest.raises(SystemExit) as exit_info:
        report_main(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_info.value.code == 2 and len(err) == 1 and err[0].startswith("drq-pref-report: error:"), err


def test_a_run_with_a_huge_csv_field_or_a_damaged_meta_is_a_note_not_a_traceback(sweep, capsys):
    """A 200,000-character field (over csv's 131,072 limit) in one run's eval.csv and a string frame in another's
    meta.json: both listed as unreadable, the rest of the sweep reported."""
    huge = sweep / "walker_walk" / "drqv2" / "seed_3" / "eval.csv"
    huge.write_text(huge.read_text() + "20000," + "9" * 200_000 + "\n")
    meta = sweep / "walker_walk" / "drqv2" / "seed_2" / "checkpoint" / "meta.json"
    meta.write_text(json.dumps({**json.loads(meta.read_text()), "frame": "ten thousand"}))
    report_main([str(sweep), "--reps", "50"])
    text = (sweep / "report" / "report.md").read_text()
    from drq_pref.foundations.text import for_markdown as md  # a note may quote a stranger's file: escaped

    assert md("seed_3: unreadable (DrqPrefError: log ") in text and md("(Error: field larger than field limit") in text
    assert md("seed_2: unreadable (DrqPrefError: checkpoint") in text and "has no frame count" in text
    assert len(json.loads((sweep / "report" / "report.json").read_text())["final_scores"]["walker_walk/drqv2"]) == 1


def test_every_run_with_a_divergence_event_is_listed_beside_its_score(sweep, capsys):
    """A run trained on through an event keeps its score in every table and is named with its events; one that
    stopped is listed too, where it stands."""
    def diverge(task, method, seed, events):
        with open(sweep / task / method / f"seed_{seed}" / "divergence.csv", "w", newline="") as f:
            w = csv.DictWriter(f, ["frame", "step", "reason", "action"])
            w.writeheader()
            w.writerows(events)

    diverge("walker_walk", "policer", 2, [{"frame": 3000, "step": 1500, "reason": "mean Q 400 is past the reward "
                                           "bound 150", "action": "train_on"},
                                          {"frame": 7000, "step": 3500, "reason": "critic_loss is nan",
                                           "action": "train_on"}])
    diverge("walker_walk", "pebble", 2, [{"frame": 5002, "step": 2501, "reason": "actor_q is nan", "action": "stop"}])
    report_main([str(sweep), "--reps", "50"])
    summary = json.loads((sweep / "report" / "report.json").read_text())
    assert summary["divergences"] == [["walker_walk", "pebble", 2, 1], ["walker_walk", "policer", 2, 2]]
    assert final_score("walker_walk", "policer", 2) in summary["final_scores"]["walker_walk/policer"]
    text = (sweep / "report" / "report.md").read_text()
    assert (f"| walker_walk / policer / seed 2 | {final_score('walker_walk', 'policer', 2):.3g} | 2 | frame 3000: "
            f"mean Q 400 is past the reward bound 150 | train_on |") in text
    assert "| walker_walk / pebble / seed 2 | at frame 5000 of 10000 | 1 | frame 5002: actor_q is nan | stop |" in text


def test_people_agreement_per_session_and_per_annotator(sweep, capsys):
    """A `teacher=human` run's feedback.csv agreement columns become a table per session, its label store one per
    annotator (pooled over sessions: ana and ben agree on two of three pairs, hand-computed as in
    test_agreement.py); a scripted run's NaN columns add no row."""
    from drq_pref.human.label_db import LabelDB

    nan = float("nan")
    agreement = {"walker_walk/pebble/1": [(1, 2, 2, 0.5, 5 / 11, 5 / 6, 0.75), (2, 2, 3, nan, nan, 1.0, nan)]}
    run = sweep / "walker_walk" / "pebble" / "seed_1"
    fields = ["frame", "session", "sampler", "query_loglik", "uniform_loglik", "reset", "annotators",
              "labels_per_pair", "cohen_kappa", "fleiss_kappa", "majority_agreement", "oracle_agreement"]
    with open(run / "feedback.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(fields)
        for session, k, people, cohen, fleiss, majority, oracle in agreement["walker_walk/pebble/1"]:
            w.writerow([2000 * session, session, "uniform", -1, -1.5, 0, people, k, cohen, fleiss, majority, oracle])
    scripted = sweep / "walker_walk" / "pebble" / "seed_3" / "feedback.csv"
    scripted.write_text("frame,session,sampler,query_loglik,uniform_loglik,reset,annotators,labels_per_pair,"
                        "fleiss_kappa\n2000,1,uniform,-1,-1.5,0,nan,nan,nan\n")
    (run / "labels").mkdir()
    db = LabelDB.at(run / "labels" / "labels.sqlite")
    db.publish(1, 2000, [(0, 10, "a", "b"), (5, 20, "c", "d"), (6, 21, "e", "f")], 2, ["left", "right", "right"])
    for pair, (ana, ben) in zip(db.pairs(1), [("left", "left"), ("right", "right"), ("equal", "left")]):
        db.submit(pair.id, ana, "ana")
        db.submit(pair.id, ben, "b|en")
    report_main([str(sweep), "--reps", "50"])
    text = (sweep / "report" / "report.md").read_text()
    assert "## People's agreement" in text
    assert "| walker_walk / pebble / seed 1 | 1 | 2000 | 2 | 2 | 0.5 | 0.455 | 83 % | 75 % |" in text
    assert "| walker_walk / pebble / seed 1 | 2 | 4000 | 2 | 3 | – | – | 100 % | – |" in text
    assert "seed 3 | 1 |" not in text  # the scripted run's NaN row
    assert "| walker_walk / pebble / seed 1 | ana | 3 | 0 | 0.5 | 100 % | 67 % |" in text  # equal ≠ the oracle
    assert "| walker_walk / pebble / seed 1 | b\\|en | 3 | 0 | 0.5 | 67 % | 67 % |" in text
    summary = json.loads((sweep / "report" / "report.json").read_text())["agreement"]
    assert list(summary) == ["walker_walk/pebble/1"]
    sessions = summary["walker_walk/pebble/1"]["sessions"]
    assert sessions[0]["fleiss_kappa"] == pytest.approx(5 / 11) and sessions[1]["cohen_kappa"] is None
    assert summary["walker_walk/pebble/1"]["annotators"]["ana"]["majority_agreement"] == 1.0


def one_line_exit(capsys, args):
    """drq-pref-report's end on a refused input: exit 2 and one stderr line, returned."""
    with pytest.raises(SystemExit) as exit_info:
        report_main(args)
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_info.value.code == 2 and len(err) == 1 and err[0].startswith("drq-pref-report: error:"), err
    return err[0]


def test_a_sweep_of_a_trillion_seeds_is_counted_not_expanded(sweep, capsys):
    """A multirun.yaml of a hundred bytes asking for seed=range(0, 10^12) (22 s and 2.85 GB to a MemoryError
    before): its size is counted from the parsed overrides and refused, in one line that says the cap, holding
    no more than a few MB."""
    import tracemalloc

    from drq_pref.foundations.errors import DrqPrefError
    from drq_pref.report.runs import expected_grid

    multirun = {"task_name": "walker_walk", "seed": 1, "method": {"name": "drqv2"},
                "hydra": {"overrides": {"task": ["seed=range(0,1000000000000)"]}}}
    (sweep / "multirun.yaml").write_text(yaml.safe_dump(multirun))
    assert (sweep / "multirun.yaml").stat().st_size < 120
    tracemalloc.start()
    try:
        with pytest.raises(DrqPrefError, match="more runs than the 100,000 a sweep may"):
            expected_grid(sweep)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 20e6, peak
    line = one_line_exit(capsys, [str(sweep), "--reps", "50"])
    assert "seed=range(0,1000000000000)" in line and "100,000" in line
    # the largest sweep allowed is still expanded, and an override beyond the three keys is never expanded
    multirun["hydra"]["overrides"]["task"] = ["task=a,b", "method=m", "seed=range(0,50000)",
                                              "lr=range(0,1000000000000)"]
    (sweep / "multirun.yaml").write_text(yaml.safe_dump(multirun))
    assert len(expected_grid(sweep)) == 100_000


@pytest.mark.parametrize("attack", ["link to /dev/zero", "fifo", "200,000 brackets", "nested dashes", "alias",
                                    "larger than 1 MiB", "nested override"])
def test_a_multirun_yaml_is_read_as_a_strangers_file(sweep, capsys, attack):
    """multirun.yaml goes through the bounded reader JSON does: a regular file only (a link is not followed, a
    FIFO not waited on), capped in bytes and in depth counted before anything is built (200,000 `[` were a
    RecursionError), no aliases; its overrides capped before Hydra's recursive parser sees them. Each: one line."""
    path = sweep / "multirun.yaml"
    path.unlink()
    overrides = {"hydra": {"overrides": {"task": ["seed=1"]}}, "seed": 1, "method": {"name": "drqv2"}}
    if attack == "link to /dev/zero":
        path.symlink_to("/dev/zero")
    elif attack == "fifo":
        os.mkfifo(path)
    elif attack == "200,000 brackets":
        path.write_text("[" * 200_000 + "]" * 200_000)
    elif attack == "nested dashes":  # block sequences, 2 bytes a level
        path.write_text("- " * 100_000 + "x\n")
    elif attack == "alias":
        path.write_text("a: &a [x, x, x, x, x, x, x, x, x]\nb: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a]\n"
                        + yaml.safe_dump(overrides))
    elif attack == "larger than 1 MiB":
        path.write_text(yaml.safe_dump(overrides) + "# padding " * 120_000 + "\n")
    else:
        overrides["hydra"]["overrides"]["task"] = ["seed=" + "[" * 2000 + "]" * 2000]
        path.write_text(yaml.safe_dump(overrides))
    line = one_line_exit(capsys, [str(sweep), "--reps", "50"])
    assert str(path) in line, line


def test_a_label_store_of_3000_names_on_one_pair_is_reported_in_one_pass(sweep, capsys):
    """3,000 annotators answering one pair (a 160 KB store: 62 s and 1.4 GB before, a κ for each of 4.5 M two of
    them): each annotator gets a row, Fleiss' κ speaks for them all, and Cohen's κ, one for every two people, is
    left out past COHEN_NAMES."""
    import sqlite3

    from drq_pref.human.label_db import LabelDB

    run = sweep / "walker_walk" / "pebble" / "seed_1"
    with open(run / "feedback.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["frame", "session", "sampler", "query_loglik", "uniform_loglik", "reset", "labels_per_pair"])
        w.writerow([2000, 1, "uniform", -1, -1.5, 0, 3000])
    (run / "labels").mkdir()
    db = LabelDB.at(run / "labels" / "labels.sqlite")
    (pair,) = db.publish(1, 2000, [(0, 10, "a", "b")], 3000, ["left"])
    with sqlite3.connect(db.path) as store:  # as a stranger writes it: one transaction, no service in between
        store.executemany("INSERT INTO labels (pair_id, annotator, choice, submitted) VALUES (?, ?, ?, ?)",
                          [(pair.id, f"annotator{i:04d}", ("left", "right", "equal")[i % 3], float(i))
                           for i in range(3000)])
    report_main([str(sweep), "--reps", "50"])
    text = (sweep / "report" / "report.md").read_text()
    rows = [line for line in text.splitlines() if line.startswith("| walker_walk / pebble / seed 1 | annotator")]
    assert len(rows) == 3000
    # a three-way tie is `equal`; the oracle says left
    assert rows[:3] == [f"| walker_walk / pebble / seed 1 | annotator000{i} | 1 | 0 | – | {majority} | {oracle} |"
                        for i, majority, oracle in ((0, "0 %", "100 %"), (1, "0 %", "0 %"), (2, "100 %", "0 %"))]
    from drq_pref.human.agreement import COHEN_NAMES

    assert f"is given up to {COHEN_NAMES} annotators" in text
