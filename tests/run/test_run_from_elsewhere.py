"""A run directory from someone else is data: what its files name is never imported or called unless the user names
it too, a small file cannot claim a large allocation, and a reward model that is not finite or not a mapping of
tensors is refused. Each attack is crafted from a real tiny run; each refusal is one line, exit 2, nothing
written."""
import collections
import functools
import io
import json
import os
import pickle
import re
import shutil
import zipfile

import numpy as np
import pytest
import torch
from cli_helpers import one_line_error, run
from tiny_runs import TINY

import drq_pref
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.run import checkpoint

SHORT = [*TINY, "method=pebble", "num_train_frames=1100", "num_eval_episodes=0"]  # one session, at frame 1000
EVAL = ["drq-pref-eval"]


@pytest.fixture(scope="module")
def source(tmp_path_factory, train_cmd):
    run_dir = tmp_path_factory.mktemp("source") / "pebble"
    out = run(train_cmd, *SHORT, f"run_dir={run_dir}")
    assert out.returncode == 0, out.stderr[-3000:]
    return run_dir


@pytest.fixture
def copy(tmp_path, source):
    """A fresh copy of the source run to tamper with."""
    run_dir = tmp_path / "theirs"
    shutil.copytree(source, run_dir)
    return run_dir


def eval_cmd(root):
    return [str(root / ".venv" / "bin" / "drq-pref-eval")]


def rewrite(path, change):
    value = json.loads(path.read_text())
    change(value)
    path.write_text(json.dumps(value))


def name_task(run_dir, task, **env_kwargs):
    """The run's settings (and its checkpoint's meta) name `task`, with env_kwargs for it."""
    def config(info):
        info["config"]["task_name"] = task
        info["config"]["env_kwargs"] = env_kwargs
    rewrite(run_dir / "run_info.json", config)
    rewrite(run_dir / "checkpoint" / "meta.json", lambda meta: meta.update(task_name=task))


def nothing_written(run_dir):
    assert not (run_dir / "evaluations").exists()


@pytest.mark.parametrize("task, module", [("os:system", "os"), ("gym:os:X", "os")])
def test_a_task_that_imports_code_is_refused_unread(root, copy, tmp_path, task, module):
    from drq_pref.run.settings import register

    register()  # as in any process that has composed a run: the schema's ${cer_delta:...} resolver is live
    marker = tmp_path / "ran"
    name_task(copy, task, command=f"touch {marker}")
    one_line_error(run(eval_cmd(root), str(copy), "--episodes", "1"),
                   rf"names task '{task}', which would import module '{module}' and run its code; nothing was "
                   rf"imported. If you trust it, name the task yourself .*--trust-code")
    with pytest.raises(DrqPrefError, match=f"which would import module '{module}'"):
        drq_pref.load(copy)
    one_line_error(run(eval_cmd(root), str(copy), "--task", "walker_walk"), r"trains task .*, not 'walker_walk'")
    assert not marker.exists()
    nothing_written(copy)


def test_a_task_the_user_names_or_trusts_is_built(root, copy, tmp_path, capfd):
    """Naming the task (or trust_code) is the user's own choice: then the factory runs, as any task they type."""
    marker = tmp_path / "ran"
    name_task(copy, "os:system", command=f"touch {marker}")
    with pytest.raises(DrqPrefError):  # os.system is no environment: it ran, then it is refused as one
        drq_pref.load(copy, task="os:system").env()
    assert marker.exists()
    marker.unlink()
    with pytest.raises(DrqPrefError):
        drq_pref.load(copy, trust_code=True).env()
    assert marker.exists()
    assert "trust_code: building task 'os:system'" in capfd.readouterr().err


def test_an_interpolation_in_the_settings_is_never_evaluated(root, copy, tmp_path):
    marker = tmp_path / "ran"
    rewrite(copy / "run_info.json", lambda info: info["config"]["cer"].update(
        delta="${cer_delta:1,os:system," + json.dumps({"command": f"touch {marker}"}) + "}"))
    one_line_error(run(eval_cmd(root), str(copy)), r"holds an interpolation at config.cer.delta .*refused")
    with pytest.raises(DrqPrefError, match="interpolation"):
        drq_pref.load(copy)
    assert not marker.exists()


@pytest.mark.parametrize("file, text, pattern", [
    ("run_info.json", "[" * 100_000 + "]" * 100_000, r"nests 100000 levels deep"),
    ("run_info.json", '{"config": {"task_name": "cartpole_balance", "task_name": "walker_walk"}}',
     r"the key 'task_name' appears twice"),
    ("run_info.json", " " * (2 << 20), r"larger than the 1,048,576 bytes"),
    ("checkpoint/meta.json", "[" * 50 + "]" * 50, r"nests 50 levels deep"),
])
def test_a_malformed_record_is_one_line(root, copy, file, text, pattern):
    (copy / file).write_text(text)
    one_line_error(run(eval_cmd(root), str(copy)), pattern)
    nothing_written(copy)


def deflated(path):
    """`path` (a torch.save file) rewritten with every record deflated."""
    tmp = path.with_name("deflating")
    with zipfile.ZipFile(path) as old, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as new:
        for info in old.infolist():
            new.writestr(info.filename, old.read(info.filename))
    tmp.replace(path)


class _Storage:
    pass


class _GiBTensor:
    def __reduce__(self):
        return torch._utils._rebuild_tensor_v2, (_Storage(), 0, (1 << 30,), (1,), False, collections.OrderedDict())


def gib_bomb(path):
    """A checkpoint file of about 1 MB holding one 1 GiB tensor of zeros in a deflated record: torch.load reads
    it (measured: +1 GiB resident) and its weights-only unpickler accepts it."""
    class Pickler(pickle.Pickler):
        def persistent_id(self, obj):
            return ("storage", torch.ByteStorage, "0", "cpu", 1 << 30) if isinstance(obj, _Storage) else None

    data = io.BytesIO()
    Pickler(data, protocol=2).dump({"agent": _GiBTensor()})
    with zipfile.ZipFile(path, "w") as archive:
        for name, text in (("data.pkl", data.getvalue()), ("byteorder", b"little"), ("version", b"3\n")):
            archive.writestr(f"archive/{name}", text)
        record = zipfile.ZipInfo("archive/data/0")
        record.compress_type = zipfile.ZIP_DEFLATED
        with archive.open(record, "w", force_zip64=True) as f:
            block = bytes(1 << 24)
            for _ in range(64):
                f.write(block)


def test_a_deflated_checkpoint_is_refused_before_it_inflates(root, copy, tmp_path):
    small = tmp_path / "small"
    shutil.copytree(copy, small)
    deflated(small / "checkpoint" / "state.pt")
    one_line_error(baseline := run(eval_cmd(root), str(small)), r"holds compressed records .*refused unread")
    gib_bomb(copy / "checkpoint" / "state.pt")
    assert (copy / "checkpoint" / "state.pt").stat().st_size < 2 << 20
    bomb = run(eval_cmd(root), str(copy))
    one_line_error(bomb, r"holds compressed records .*refused unread")
    print(f"peak RSS: refusing the 1 GiB bomb {bomb.peak_rss_kb} kB, a small deflated file {baseline.peak_rss_kb} kB")
    assert bomb.peak_rss_kb - baseline.peak_rss_kb < 100_000, (bomb.peak_rss_kb, baseline.peak_rss_kb)
    nothing_written(copy)


class _Reduces:
    """An object that pickles as `function(*args)`: what a crafted checkpoint makes torch's unpickler call."""

    def __init__(self, function, *args):
        self.function, self.args = function, args

    def __reduce__(self):
        return self.function, self.args


@pytest.mark.parametrize("crafted, called", [
    (_Reduces(bytes, 1 << 36), r"__builtin__.bytes\(68719476736\)"),  # 64 GiB of zeros from a few bytes
    (_Reduces(np.ndarray, (3 * 10 ** 8,), np.dtype("O")), r"numpy.dtype\('O8'"),  # 2.4 GB of pointers
    (_Reduces(np.ndarray, (3 * 10 ** 8,), np.dtype("f8")), r"numpy.ndarray\(\(300000000,\)"),
    (torch.zeros(1).expand(10 ** 9),  # one float that a copy makes 4 GB
     r"torch._utils._rebuild_tensor_v2\(storage, 0, \(1000000000,\), \(0,\)"),
])
def test_a_pickle_that_claims_memory_it_does_not_hold_is_refused(tmp_path, crafted, called):
    """Calls the weights-only unpickler allows, with arguments that would allocate what the file does not hold:
    refused from the pickle looked at, before torch reads it."""
    path = tmp_path / "state.pt"
    torch.save({"agent": {"counters": crafted}}, path)
    with pytest.raises(DrqPrefError, match=rf"calls {called}.*never does .*refused unread, nothing in it was run"):
        checkpoint.load_data(path)
    torch.save({"a": torch.zeros(3), "rng": np.random.default_rng(0).bit_generator.state}, path)
    assert torch.equal(checkpoint.load_data(path)["a"], torch.zeros(3))


@pytest.mark.parametrize("odd", ["fifo", "link"])
def test_a_checkpoint_file_that_is_a_fifo_or_a_link_is_refused_unread(root, copy, tmp_path, odd):
    """A FIFO would hang the reader for good, a link would read what it points at."""
    target = copy / "checkpoint" / "state.pt"
    target.unlink()
    os.mkfifo(target) if odd == "fifo" else target.symlink_to(tmp_path / "elsewhere.pt")
    out = run(eval_cmd(root), str(copy), timeout=60)
    one_line_error(out, r"holds state.pt, which is not a regular file \(a link, FIFO, folder or device\)")
    nothing_written(copy)


def test_an_array_header_larger_than_its_file_is_refused(root, copy, tmp_path):
    """A replay array whose header claims more rows than the file holds: refused by the export, which reads the
    buffer, and by a resume, before numpy allocates."""
    path = copy / "checkpoint" / "replay_rewards.npy"
    data = path.read_bytes()
    path.write_bytes(data.replace(b"'shape': (", b"'shape': (9999999", 1))
    with pytest.raises(DrqPrefError, match=r"replay_rewards.npy declares float32 \[9999999.*refused unread"):
        checkpoint.load_at(copy / "checkpoint")
    out = run([str(root / ".venv" / "bin" / "drq-pref-label")], str(copy),
              "--export-dataset", str(tmp_path / "out"))
    one_line_error(out, r"replay_rewards.npy|unreadable")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("counters", [{"total": 10 ** 15}, {"capacity": 10 ** 12}, {"committed": "all"}])
def test_replay_counters_that_disagree_with_its_rows_are_refused(root, copy, tmp_path, counters):
    """A buffer is sized by its capacity and indexed by its total: numbers in a file, held to the rows it holds."""
    path = copy / "checkpoint" / "state.pt"
    state = checkpoint.load_data(path)
    state["replay"].update(counters)
    torch.save(state, path)
    out = run([str(root / ".venv" / "bin" / "drq-pref-label")], str(copy), "--export-dataset", str(tmp_path / "out"))
    one_line_error(out, r"replay buffer says capacity .* they do not agree")
    assert not (tmp_path / "out").exists()


def test_settings_that_build_a_larger_network_than_saved_are_refused_unbuilt(root, copy):
    rewrite(copy / "run_info.json", lambda info: info["config"].update(hidden_dim=1 << 20))
    out = run(eval_cmd(root), str(copy))
    one_line_error(out, r"does not fit .*settings: the agent's .* is \[.*\] there, the settings make it \[.*1048576")
    nothing_written(copy)


@pytest.mark.parametrize("change, pattern", [
    (lambda c: c.update(lr=-1), r"run_info.json: lr must be a positive number, got -1"),
    (lambda c: c.update(image_size=100000), r"image_size must be an integer in 16..1024, got 100000"),
    (lambda c: c.update(seed=2 ** 70), r"seed must be an integer in 0..2147483647"),
    (lambda c: c.update(num_threads="x"), r"does not hold settings this version reads \(ValidationError"),
    (lambda c: c.pop("hidden_dim"), r"lacks the settings hidden_dim"),
])
def test_a_runs_settings_are_checked_as_a_runs_own_before_anything_is_built(copy, change, pattern):
    rewrite(copy / "run_info.json", lambda info: change(info["config"]))
    with pytest.raises(DrqPrefError, match=pattern):
        drq_pref.load(copy)


def test_env_kwargs_a_run_gives_a_gymnasium_env_count_as_its_code(copy):
    """They go to the env's constructor: max_episode_steps=10**9 would make an evaluation that never ends."""
    name_task(copy, "gym:InvertedPendulum-v5", max_episode_steps=10 ** 9)
    pattern = r"gives task 'gym:InvertedPendulum-v5' the env_kwargs .* go to its environment's constructor"
    with pytest.raises(DrqPrefError, match=pattern):
        drq_pref.load(copy)


def test_a_number_past_floats_is_refused_and_the_report_reads_on(root, copy, source, tmp_path):
    """1e999 parses to infinity; one such run is a note in the report, not the end of it."""
    sweep = tmp_path / "sweep"
    shutil.copytree(source, sweep / "good")
    shutil.move(copy, sweep / "bad")
    (sweep / "bad" / "run_info.json").write_text(
        (sweep / "bad" / "run_info.json").read_text().replace('"num_train_frames": 1100', '"num_train_frames": 1e999'))
    with pytest.raises(DrqPrefError, match=r"1e999 is not a finite number"):
        drq_pref.load(sweep / "bad")
    out = run([str(root / ".venv" / "bin" / "drq-pref-report"), str(sweep), "--out", str(tmp_path / "report")])
    assert out.returncode == 0, out.stderr[-2000:]
    assert "1e999 is not a finite number" in (tmp_path / "report" / "report.md").read_text()


def test_a_log_too_wide_to_read_is_refused_on_its_bytes(copy):
    from drq_pref.foundations.files import read_rows

    (copy / "eval.csv").write_bytes(b"frame,episode_return\n" + b"," * 300_000 + b"\n")
    with pytest.raises(DrqPrefError, match=r"a line of 300,001 fields, more than a log's 256"):
        read_rows(copy / "eval.csv")


@pytest.mark.parametrize("part, what", [("agent", "the agent"), ("reward_source", "the reward ensemble")])
def test_weights_that_are_not_finite_are_refused_when_a_run_is_loaded(copy, part, what):
    path = copy / "checkpoint" / "state.pt"
    state = checkpoint.load_data(path)
    weights = state["agent"]["actor"] if part == "agent" else state["reward_source"]["ensemble"]["members"]
    next(iter(weights.values())).fill_(float("nan"))
    torch.save(state, path)
    with pytest.raises(DrqPrefError, match=rf"{what}'s .* holds NaN or infinite values: refused"):
        drq_pref.load(copy, device="cpu")


def saved_ensemble(run_dir, change):
    """The checkpoint's reward model changed by `change(feedback_state)` and saved back as torch.save writes it."""
    path = run_dir / "checkpoint" / "state.pt"
    state = checkpoint.load_data(path)
    change(state["reward_source"])
    torch.save(state, path)


@pytest.mark.parametrize("change, pattern, modes", [
    (lambda s: s.pop("ensemble"), r"holds no reward model", ["fine_tune"]),
    (lambda s: s["ensemble"].update(members=[1, 2]), r"not a mapping of named tensors \(found list\)", ["frozen"]),
    (lambda s: next(iter(s["ensemble"]["members"].values())).fill_(float("nan")), r"holds NaN or infinite values",
     ["fine_tune", "frozen"]),  # frozen, NaN weights would give every step a NaN reward
])
def test_a_reward_model_that_is_not_data_to_train_on_is_refused(train_cmd, copy, tmp_path, change, pattern, modes):
    saved_ensemble(copy, change)
    for mode in modes:
        out = run(train_cmd, *SHORT, f"reward.init_from={copy}", f"reward.init_mode={mode}",
                  f"run_dir={tmp_path / mode}")
        one_line_error(out, rf"reward.init_from=.*: .*{pattern}")
        assert not (tmp_path / mode).exists()


# Weights checked by what they are: torch's load_state_dict would copy a complex tensor's real part (with a
# warning), turn integers into floats, and keep an Adam moment of another shape or a NaN one; each is refused in
# one line by whichever path loads it, before anything is trained or played.
def complex_weight(weights, opt):
    key = next(iter(weights))
    weights[key] = torch.complex(torch.full_like(weights[key], float("nan")), torch.zeros_like(weights[key]))
    return key, r"has dtype complex64, not float32"


def integer_weight(weights, opt):
    key = next(iter(weights))
    weights[key] = weights[key].to(torch.int32)
    return key, r"has dtype int32, not float32"


def moment_of_another_shape(weights, opt):
    moments = opt["state"][0]
    moments["exp_avg_sq"] = moments["exp_avg_sq"].flatten()
    return "state.0.exp_avg_sq", r"has shape \[\d+\], not \[\d+(, \d+)+\]"


def nan_moment(weights, opt):
    moment = opt["state"][0]["exp_avg"]
    moment[(0,) * moment.dim()] = float("nan")
    return "state.0.exp_avg", r"holds NaN or infinite values"


def complex_nan_moment(weights, opt):
    """A NaN where a reader that tests only floating-point tensors would not look (Adam casts it to a float NaN)."""
    moment = opt["state"][0]["exp_avg"]
    opt["state"][0]["exp_avg"] = torch.complex(torch.full_like(moment, float("nan")), torch.zeros_like(moment))
    return "state.0.exp_avg", r"has dtype complex64, not float32"


ATTACKS = [complex_weight, integer_weight, moment_of_another_shape, nan_moment]
# a reader of a run (drq_pref.load, drq-pref-eval) refused a float NaN anywhere in the state before
READ_BACK = [complex_weight, integer_weight, moment_of_another_shape, complex_nan_moment]
# where a part's weights and their optimiser lie in a checkpoint, what the line calls the part, and their keys there
PARTS = {"agent": (("agent", "actor"), ("agent", "actor_opt"), "the agent", "actor.", "actor_opt."),
         "ensemble": (("reward_source", "ensemble", "members"), ("reward_source", "ensemble", "opt"),
                      "the reward ensemble", "members.", "opt.")}


def tamper(run_dir, part, attack, called=None):
    """The checkpoint's `part` changed by `attack`; the pattern of the line that must refuse it, which calls the
    part `called` (default: as a checkpoint's reader does)."""
    path = run_dir / "checkpoint" / "state.pt"
    state = checkpoint.load_data(path)
    weights_at, opt_at, what, weights_key, opt_key = PARTS[part]
    dig = lambda keys: functools.reduce(lambda d, k: d[k], keys, state)  # noqa: E731
    key, why = attack(dig(weights_at), dig(opt_at))
    torch.save(state, path)
    name = f"{called or what}'s {opt_key if key.startswith('state.') else weights_key}{key}"
    return rf"{re.escape(name)} {why}: refused$"


@pytest.mark.parametrize("part", PARTS)
@pytest.mark.parametrize("attack", READ_BACK)
def test_load_refuses_weights_that_are_not_what_the_network_holds(copy, part, attack):
    pattern = tamper(copy, part, attack)
    with pytest.raises(DrqPrefError) as refused:
        drq_pref.load(copy, device="cpu")
    assert "\n" not in str(refused.value) and re.search(rf"^checkpoint .*: {pattern}", str(refused.value))


@pytest.mark.parametrize("attack", READ_BACK)
def test_eval_refuses_weights_that_are_not_what_the_network_holds(root, copy, attack):
    pattern = tamper(copy, "agent", attack)
    one_line_error(run(eval_cmd(root), str(copy), "--episodes", "1"), rf"checkpoint .*: {pattern}")
    nothing_written(copy)


@pytest.mark.parametrize("part", PARTS)
@pytest.mark.parametrize("attack", ATTACKS)
def test_a_resume_refuses_weights_that_are_not_what_the_network_holds(train_cmd, copy, part, attack):
    pattern = tamper(copy, part, attack)
    before = {name: (copy / name).read_bytes() for name in ("train.csv", "feedback.csv", "checkpoint/meta.json")}
    out = run(train_cmd, *SHORT, "num_train_frames=1200", "resume=true", f"run_dir={copy}")
    one_line_error(out, rf"checkpoint in .*: {pattern}")
    assert {name: (copy / name).read_bytes() for name in before} == before  # nothing trained, nothing saved


@pytest.mark.parametrize("attack", ATTACKS)
def test_reward_init_from_refuses_weights_that_are_not_what_the_network_holds(train_cmd, copy, tmp_path, attack):
    pattern = tamper(copy, "ensemble", attack, called="its reward model")
    out = run(train_cmd, *SHORT, f"reward.init_from={copy}", "reward.init_mode=frozen", f"run_dir={tmp_path / 'run'}")
    one_line_error(out, rf"reward.init_from=.*: {pattern}")
    assert not (tmp_path / "run").exists()
