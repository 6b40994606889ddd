"""Preference datasets (docs/dataset.md): a tiny PEBBLE oracle run exported, loaded without torch, and trained on
exactly as the run trained; its clips re-render; a teacher=human run keeps every label's annotator and time; a
damaged, foreign or misfitting dataset and a bad export are one line each."""
import json
import shutil
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from cli_helpers import one_line_error, rows, run
from tiny_runs import TINY

from drq_pref.cli.label import export_run
from drq_pref.run.saved_state import SavedState
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.preference.dataset import check_fits, load_dataset, scripted_labels, to_replay
from drq_pref.preference.dataset_export import write_dataset
from drq_pref.preference.preference_store import PreferenceStore
from drq_pref.preference.reward import RewardEnsemble
from drq_pref.preference.reward_learning import train_reward
from drq_pref.run import checkpoint

BIN = Path(sys.executable).parent
# two sessions (frames 1000 and 2000) of 4 queries; windows of 10 + 2·1 steps, so the time shift is exercised
RUN = [*TINY, "method=pebble", "num_train_frames=2100", "feedback.queries_per_session=4", "reward.time_shift=1",
       "reward.time_crop=1", "reward.aug_ratio=2"]


@pytest.fixture(scope="module")
def oracle_run(tmp_path_factory, train_cmd):
    run_dir = tmp_path_factory.mktemp("oracle") / "run"
    out = run(train_cmd, *RUN, f"run_dir={run_dir}")
    assert out.returncode == 0, out.stderr[-3000:]
    return run_dir


@pytest.fixture(scope="module")
def exported(oracle_run, tmp_path_factory):
    out_dir = tmp_path_factory.mktemp("export") / "dataset"
    began = time.perf_counter()
    dataset = export_run(oracle_run, out_dir)
    took = time.perf_counter() - began
    size = sum(p.stat().st_size for p in out_dir.iterdir())
    print(f"\nexport of {len(dataset)} pairs: {took:.2f} s, {size / 1e6:.2f} MB "
          f"({size / 1e6 / len(dataset) * 100:.1f} MB per 100 pairs)")
    return out_dir


def original(run_dir):
    """The run's own replay buffer and preference store, as its newest checkpoint holds them."""
    saved = SavedState(run_dir)
    return saved.replay(), saved.preference_store()


def test_an_oracle_run_exports_a_dataset_that_loads_without_torch(oracle_run, exported):
    code = ("import sys, time; from drq_pref.preference.dataset import load_dataset; t = time.perf_counter(); "
            f"d = load_dataset({str(exported)!r}); t = time.perf_counter() - t; "
            "assert 'torch' not in sys.modules, 'torch was imported'; print(len(d), round(t, 3))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    pairs, seconds = out.stdout.split()
    print(f"\nload of {pairs} pairs without torch: {seconds} s")
    dataset = load_dataset(exported)
    meta, a = dataset.meta, dataset.arrays
    assert meta["format"] == "drq_pref.preference_dataset" and meta["version"] == 1
    assert (meta["task"], meta["segment"], meta["time_shift"], meta["window"]) == ("cartpole_balance", 10, 1, 12)
    assert (meta["action_repeat"], meta["frame_stack"], meta["image_size"], meta["render_quality"]) == (8, 3, 32,
                                                                                                          "fast")
    assert meta["code"]["drq_pref"] and meta["source"]["teacher"] == "oracle" and meta["rerenders"]
    sessions = rows(oracle_run / "feedback.csv")
    n = sum(int(r["labels_session"]) for r in sessions)
    assert len(dataset) == n == 8 and meta["counts"] == {"pairs": 8, "labels": 8, "pairs_evicted": 0}
    assert a["frames"].shape == (8, 2, 3 + 12, 3, 32, 32) and a["frames"].dtype == np.uint8
    assert a["actions"].shape == (8, 2, 12, 1) and a["physics"].shape[:3] == (8, 2, 12)
    assert a["session"].tolist() == [1] * 4 + [2] * 4 and a["frame"].tolist() == [1000] * 4 + [2000] * 4
    assert dataset.labels["annotator"] == ["oracle"] * 8 and dataset.labels["time"] == [None] * 8
    assert [{"left": 0.0, "right": 1.0, "equal": 0.5}[c] for c in dataset.labels["choice"]] == a["target"].tolist()
    buffer, store = original(oracle_run)
    # the stacked observations and true rewards of every window are the run's own
    for i in (0, 7):
        for side, starts in enumerate((store.starts_1, store.starts_2)):
            obs, true = buffer.window(starts[i] - 1, 12, "obs", "true_reward")
            assert np.array_equal(dataset.observations(i, side), obs)
            assert np.array_equal(a["true_rewards"][i, side], true)


def buffer_obs_shape(buffer):
    return (buffer.frame_stack * buffer.frame_shape[0], *buffer.frame_shape[1:])


def trained(store, buffer):
    torch.manual_seed(0)
    ensemble = RewardEnsemble(buffer_obs_shape(buffer), 1, torch.device("cpu"), 2, lr=1e-3, hidden_dim=16,
                              precision="fp32", image_shift=2)
    train_reward(ensemble, store, buffer, epochs=2, batch_size=3, aug_ratio=2, crop=1,
                 rng=np.random.default_rng(0))
    return ensemble.members.state_dict()


def test_the_dataset_trains_the_reward_exactly_as_the_run_did(oracle_run, exported):
    buffer, store = original(oracle_run)
    rebuilt, rebuilt_store = to_replay(load_dataset(exported))
    assert np.array_equal(rebuilt_store.targets, store.targets)
    expected, got = trained(store, buffer), trained(rebuilt_store, rebuilt)
    assert expected.keys() == got.keys()
    assert all(torch.equal(expected[k], got[k]) for k in expected)


def test_a_clip_rerendered_from_the_dataset_equals_the_runs(oracle_run, exported):
    from drq_pref.envs import make_env
    from drq_pref.human.clips import render_clip

    dataset = load_dataset(exported)
    m = dataset.meta
    fresh = lambda: make_env(m["task"], 0, m["action_repeat"], m["frame_stack"], m["image_size"],  # noqa: E731
                             m["render_quality"])
    buffer, store = original(oracle_run)
    rebuilt, rebuilt_store = to_replay(dataset)
    for i, side in ((0, 1), (5, 0)):
        starts, new = (store.starts_1, rebuilt_store.starts_1) if side == 0 else (store.starts_2,
                                                                                 rebuilt_store.starts_2)
        clip = render_clip(fresh(), buffer, int(starts[i]), 10, 48)
        assert clip.shape == (10, 48, 48, 3) and clip.std() > 0
        assert np.array_equal(render_clip(fresh(), rebuilt, int(new[i]), 10, 48), clip)


def test_a_human_runs_labels_keep_annotator_time_session_and_frame(oracle_run, tmp_path):
    """The oracle run as if people had labelled it: the same pairs published to a label store, answered with the
    store's targets by two annotators, and one pair in front that everybody skipped (so it never reached the
    store)."""
    from drq_pref.human.label_db import LabelDB

    run_dir = tmp_path / "human"
    shutil.copytree(oracle_run, run_dir)
    info = json.loads((run_dir / "run_info.json").read_text())
    info["config"]["teacher"]["name"] = "human"
    (run_dir / "run_info.json").write_text(json.dumps(info))
    _, store = original(oracle_run)
    (run_dir / "labels").mkdir()
    db = LabelDB.at(run_dir / "labels" / "labels.sqlite")
    choice = {0.0: "left", 1.0: "right", 0.5: "equal"}
    for session, frame, pairs in ((1, 1000, range(4)), (2, 2000, range(4, 8))):
        published = db.publish(session, frame, [(3, 5, "a", "b")] + [
            (int(store.starts_1[i]), int(store.starts_2[i]), "a", "b") for i in pairs])
        db.submit(published[0].id, "skip", "ann")
        for p, i in zip(published[1:], pairs):
            db.submit(p.id, choice[float(store.targets[i])], "ann" if i % 2 else "bea")
        db.close_session(session)
    out = run([str(BIN / "drq-pref-label")], str(run_dir), "--export-dataset", str(tmp_path / "ds"))
    assert out.returncode == 0 and "8 pairs, 8 labels written" in out.stdout, out.stderr
    dataset = load_dataset(tmp_path / "ds")
    assert dataset.meta["source"]["teacher"] == "human" and dataset.meta["source"]["labels_from"] == "label store"
    assert dataset.labels["pair"] == list(range(8))
    assert dataset.labels["annotator"] == ["bea", "ann"] * 4
    assert all(isinstance(t, float) and t > 1.7e9 for t in dataset.labels["time"])
    assert dataset.arrays["session"].tolist() == [1] * 4 + [2] * 4
    assert dataset.arrays["frame"].tolist() == [1000] * 4 + [2000] * 4
    # a label store that is not this run's
    with sqlite3.connect(run_dir / "labels" / "labels.sqlite") as con:
        con.execute("UPDATE pairs SET start_1 = start_1 + 1")
    with pytest.raises(DrqPrefError, match="is not in .* the label store is not this run's"):
        export_run(run_dir, tmp_path / "ds2")
    assert not (tmp_path / "ds2").exists()


def toy_buffer(reward=None):
    """A replay buffer of five 20-step episodes of 8-pixel frames stacked 3 deep in 60 rows (the first two are
    evicted), its rewards normal (or `reward` into step 82)."""
    import dm_env

    from drq_pref.envs.timestep import TimeStep
    from drq_pref.rl.replay import ReplayBuffer

    rng = np.random.default_rng(0)
    buffer = ReplayBuffer(60, (9, 8, 8), (2,), frame_stack=3)
    for t in range(100):
        kind = dm_env.StepType.FIRST if t % 20 == 0 else dm_env.StepType.LAST if t % 20 == 19 else dm_env.StepType.MID
        value = reward if reward is not None and t == 82 else float(rng.normal())
        buffer.add(TimeStep(kind, value, 1.0, rng.integers(0, 256, (9, 8, 8), np.uint8),
                            rng.uniform(-1, 1, size=2).astype(np.float32)))  # an action spec's bounds
    return buffer


def test_windows_at_an_episode_start_and_after_the_buffer_wrapped_keep_their_observations(tmp_path):
    """Stacking clamps at an episode's first frame: the dataset bakes that in. A pair FIFO eviction dropped is
    left out (and counted); a buffer without simulator states gives a dataset without them."""
    buffer = toy_buffer()
    store = PreferenceStore(5)
    store.add([40, 10, 61, 85], [45, 50, 80, 62], [0.0, 1.0, 0.5, 1.0])  # steps 0 and 1 of an episode; one evicted
    labels = scripted_labels(store, "oracle", np.array([1, 1, 2, 2]), np.array([10, 10, 20, 20]))
    meta = {"task": "toy", "action_repeat": 1, "image_size": 8, "render_quality": "fast"}
    dataset = write_dataset(tmp_path / "ds", buffer, store, meta, labels)
    assert dataset.meta["counts"] == {"pairs": 3, "labels": 3, "pairs_evicted": 1} and not dataset.meta["rerenders"]
    loaded = load_dataset(tmp_path / "ds")
    assert loaded.labels["pair"] == [0, 1, 2] and loaded.labels["choice"] == ["left", "equal", "right"]
    assert loaded.arrays["session"].tolist() == [1, 2, 2] and "physics" not in loaded.arrays
    rebuilt, rebuilt_store = to_replay(loaded)
    for old, new in ((store.starts_1[[0, 2, 3]], rebuilt_store.starts_1), (store.starts_2[[0, 2, 3]],
                                                                           rebuilt_store.starts_2)):
        for got, expected in zip(rebuilt.window(new, 5, "obs", "action", "reward"),
                                 buffer.window(old, 5, "obs", "action", "reward")):
            assert np.array_equal(got, expected)
    assert np.array_equal(loaded.observations(0, 0), buffer.window(40, 5, "obs")[0])
    with pytest.raises(DrqPrefError, match="exists and is not an empty folder"):
        write_dataset(tmp_path / "ds", buffer, store, meta, labels)


def test_an_export_of_values_a_reader_would_refuse_writes_nothing(tmp_path):
    """Poison in a run (a NaN or out-of-range target, a NaN reward, a label's NaN time, a frame too large) is
    refused by write_dataset in one line before anything is written: no dataset, no partial folder."""
    meta = {"task": "toy", "action_repeat": 1, "image_size": 8, "render_quality": "fast"}

    def refused(pattern, targets=(0.0, 1.0, 0.5, 1.0), reward=None, time=None, **edit):
        buffer, store = toy_buffer(reward), PreferenceStore(5)
        store.add([40, 10, 61, 85], [45, 50, 80, 62], targets)  # the pair at 10 is evicted: the store's pair 1
        labels = scripted_labels(store, "oracle", np.array([1, 1, 2, 2]), np.array([10, 10, 20, 20]))
        labels.time[0] = time
        with pytest.raises(DrqPrefError, match=pattern) as caught:
            write_dataset(tmp_path / "ds", buffer, store, {**meta, **edit}, labels)
        assert "\n" not in str(caught.value)
        assert sorted(tmp_path.iterdir()) == []  # neither the dataset nor the folder it is written in

    refused(r"^pair 0 of the preference store holds nan in its target \(3 pairs in all\): target must be finite, "
            r"in \[0, 1\]; a reader would refuse the dataset: nothing was written to .*ds$",
            targets=(np.nan, 1.0, 50.0, -3.0))
    refused(r"^pair 3 of the preference store holds -3.0 in its target \(1 pairs", targets=(0.0, np.nan, 1.0, -3.0))
    refused(r"^pair 2 of the preference store holds nan in its rewards \(1 pairs in all\): rewards must be finite",
            reward=np.nan)  # in the window from 80 only: the store's pair 2, the dataset's pair 1
    refused(r"^the labels to export have a time that is neither null nor Unix seconds .*nothing was written",
            time=float("nan"))
    refused(r"^the run's image_size is 2048; a dataset's is 1 to 1024, a reader would refuse", image_size=2048)


def damaged(exported, tmp_path, name):
    copy = tmp_path / name
    shutil.copytree(exported, copy)
    return copy


def refused(path, pattern):
    with pytest.raises(DrqPrefError, match=pattern) as caught:
        load_dataset(path)
    assert "\n" not in str(caught.value)


def test_a_damaged_or_foreign_dataset_is_one_line(exported, tmp_path):
    truncated = damaged(exported, tmp_path, "truncated")
    data = (truncated / "actions.npy").read_bytes()
    (truncated / "actions.npy").write_bytes(data[:-40])
    refused(truncated, r"actions.npy has \d+ bytes, dataset.json says \d+: truncated")
    flipped = damaged(exported, tmp_path, "flipped")
    data = bytearray((flipped / "frames.npz").read_bytes())
    data[len(data) // 2] ^= 0xFF
    (flipped / "frames.npz").write_bytes(bytes(data))
    refused(flipped, "frames.npz does not match its SHA-256")
    missing = damaged(exported, tmp_path, "missing")
    (missing / "target.npy").unlink()
    refused(missing, "target.npy is missing")
    half = damaged(exported, tmp_path, "half")
    (half / "dataset.json").unlink()
    refused(half, "is not a preference dataset")
    for name, edit, pattern in (("foreign", {"format": "hdf5_things"}, "not a drq_pref preference dataset"),
                                ("future", {"version": 2}, "of version 2; this drq_pref reads version 1"),
                                ("hand_edited", {"segment": 50}, "frames should be .* of 52-step windows")):
        copy = damaged(exported, tmp_path, name)
        meta = json.loads((copy / "dataset.json").read_text())
        (copy / "dataset.json").write_text(json.dumps({**meta, **edit}))
        refused(copy, pattern)
    (tmp_path / "garbled").mkdir()
    (tmp_path / "garbled" / "dataset.json").write_text("{not json")
    refused(tmp_path / "garbled", "dataset.json is not JSON")


def test_a_dataset_of_another_task_or_segment_does_not_fit(exported):
    dataset = load_dataset(exported)
    check_fits(dataset, "cartpole_balance", 10, time_shift=1, frame_stack=3, image_size=32, action_dim=1)
    with pytest.raises(DrqPrefError, match=r"task 'cartpole_balance' \(the run's: 'walker_walk'\), segment 10 "
                                           r"\(the run's: 50\)$"):
        check_fits(dataset, "walker_walk", 50, frame_stack=3)


def test_a_bad_export_is_one_line_and_writes_nothing(oracle_run, exported, tmp_path):
    label = [str(BIN / "drq-pref-label")]
    out = run(label, str(oracle_run), "--export-dataset", str(exported))  # exists, not empty
    one_line_error(out, "exists and is not an empty folder")
    listed = json.loads((exported / "dataset.json").read_text())["files"]
    assert sorted(p.name for p in exported.iterdir()) == sorted([*listed, "dataset.json"])
    out = run(label, str(tmp_path / "nowhere"), "--export-dataset", str(tmp_path / "ds"))
    one_line_error(out, "is not a run directory")
    (tmp_path / "empty").mkdir()  # an empty folder is filled
    drqv2 = tmp_path / "drqv2"
    shutil.copytree(oracle_run, drqv2)
    state = checkpoint.load_data(drqv2 / "checkpoint" / "state.pt")
    del state["reward_source"]
    torch.save(state, drqv2 / "checkpoint" / "state.pt")
    out = run(label, str(drqv2), "--export-dataset", str(tmp_path / "empty"))
    one_line_error(out, "learns no reward from preferences")
    assert not any((tmp_path / "empty").iterdir()) and not list(tmp_path.glob(".*partial*"))
    # a checkpoint whose preference store holds NaN and out-of-range targets (it exported them, exit 0, before)
    poisoned = tmp_path / "poisoned"
    shutil.copytree(oracle_run, poisoned)
    state = checkpoint.load_data(poisoned / "checkpoint" / "state.pt")
    targets = np.asarray(state["reward_source"]["store"]["targets"], np.float32).copy()
    targets[:3] = [np.nan, 50, -3]
    state["reward_source"]["store"]["targets"] = targets
    torch.save(state, poisoned / "checkpoint" / "state.pt")
    out = run(label, str(poisoned), "--export-dataset", str(tmp_path / "poison"))
    one_line_error(out, r"pair 0 of the preference store holds nan in its target \(3 pairs in all\): target must "
                        r"be finite, in \[0, 1\]; a reader would refuse the dataset: nothing was written")
    assert not (tmp_path / "poison").exists() and not list(tmp_path.glob(".*partial*"))


def test_the_dataset_pages_reader_reads_an_exported_dataset(root, exported, tmp_path):
    """docs/dataset.md's block (numpy and JSON only) on a dataset a run exported: its observations are the
    dataset's own."""
    import subprocess
    import sys

    from page_blocks import python_blocks

    (block,) = python_blocks(root / "docs" / "dataset.md")
    script = tmp_path / "read.py"
    script.write_text(block.replace('Path("DIR")', f'Path({str(exported)!r})')
                      + "\nprint(obs.shape, obs.dtype)\n")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().endswith("uint8")
