"""Bad input, tried wide: every malformed input ends in one clear line and a non-zero exit, and leaves any run
directory as it was. Config mistakes go through the CLI in-process (each takes a fraction of a second); what
involves the machine (unwritable directories, a full disk, damaged checkpoints) runs `drq-pref-train` for real.
"""
import io
import json
import os
import re
import shutil
from contextlib import redirect_stderr, redirect_stdout

import pytest
from cli_helpers import one_line_error, run
from tiny_runs import TINY_CLI as TINY

from drq_pref.cli import train as train_cli

CONFIG_MISTAKES = [
    # unknown keys and malformed overrides
    (["foo=1"], r"unknown config key 'foo'"),
    (["feedback.segmnt=3"], r"unknown config key 'feedback.segmnt'"),
    (["+bogus=1"], r"'\+bogus=1' adds a key the trainer does not read"),
    (["~lr"], r"'~lr' deletes a key the trainer needs"),
    (["lr=["], r"bad override: "),
    (["reward.semi_supervised.ratio=abc"], r"reward.semi_supervised.ratio must be a positive integer, got 'abc'"),
    # wrong types
    (["batch_size=abc"], r"batch_size must be a positive integer, got 'abc'"),
    (["batch_size=[1,2]"], r"batch_size must be a positive integer, got \[1, 2\]"),
    (["batch_size=true"], r"batch_size must be a positive integer, got True"),
    (["lr=fast"], r"lr must be a positive number, got 'fast'"),
    (["seed=1.5"], r"seed must be an integer"),
    # out-of-range values
    (["num_train_frames=0"], r"num_train_frames must be a positive integer, got 0"),
    (["frame_stack=0"], r"frame_stack must be a positive integer"),
    (["action_repeat=-2"], r"action_repeat must be a positive integer"),
    (["image_size=8"], r"image_size must be an integer in 16..1024, got 8 \(16 for the conv encoder\)"),
    (["image_size=100000"], r"image_size must be an integer in 16..1024, got 100000"),
    (["seed=-1"], r"seed must be an integer in 0..2147483647, got -1"),
    (["seed=4294967296"], r"seed must be an integer in 0..2147483647, got 4294967296"),
    (["nstep=0"], r"nstep must be a positive integer"),
    (["num_seed_frames=-1"], r"num_seed_frames must be an integer >= 0"),
    (["discount=1.5"], r"discount must be a number in \(0, 1\], got 1.5"),
    (["lr=-1"], r"lr must be a positive number, got -1"),
    (["replay_mixing.recent_ratio=1.5"], r"replay_mixing.recent_ratio must be a number in \[0, 1\]"),
    # unknown names
    (["task=walker_wlak"], r"unknown task 'walker_wlak'.*valid tasks: .*walker_walk"),
    (["method=dpo"], r"unknown method 'dpo': choose one of .*policer"),
    (["precision=fp8"], r"unknown precision 'fp8'"),
    (["render_quality=ultra"], r"unknown render_quality 'ultra'"),
    (["stddev_schedule=linear(1,0.1)"], r"stddev_schedule"),
    (["device=tpu"], r"device"),
    # preference learning
    (["method=policer", "cer.rho=1.5"], r"cer.rho must be a number in \(0, 1\)"),
    (["method=policer", "cer.scope=everything"], r"unknown cer.scope 'everything'"),
    (["method=policer", "cer.order=whenever"], r"unknown cer.order 'whenever': choose one of train_reset_retrain"),
    (["method=pebble", "reward.optimizer_step=each"], r"unknown reward.optimizer_step 'each': choose one of per_member"),
    (["method=qpa", "replay_mixing.until=never"], r"unknown replay_mixing.until 'never'"),
    (["method=qpa", "sampler.name=disagreement"], r"disagreement needs reward.ensemble_size >= 2"),
    (["method=pebble", "feedback.first_session.updates=-1"], r"feedback.first_session.updates must be an integer >= 0"),
    (["method=pebble", "feedback.first_session.reset_critic=sometimes"], r"reset_critic must be true or false"),
    (["method=surf", "reward.semi_supervised.batch_ratio=0"], r"reward.semi_supervised.batch_ratio must be a positive integer, got 0"),
    (["method=policer", "sampler.alpha=-1"], r"sampler.alpha must be a non-negative number"),
    (["method=pebble", "sampler.name=greedy"], r"unknown sampler 'greedy'"),
    (["method=pebble", "teacher.name=perfect"], r"unknown teacher 'perfect'"),
    (["sampler.name=greedy"], r"unknown sampler 'greedy'"),  # drqv2 does not sample, but a typo is still one
    (["teacher.name=perfect"], r"unknown teacher 'perfect'"),
    (["method=pebble", "reward.stop_accuracy=1.5"], r"reward.stop_accuracy must be a number in \(0, 1\]"),
    (["method=policer", "cer.delta=-5"], r"cer.delta must be a positive number"),
    (["method=policer", "sampler.pool_scale=0"], r"cannot ask for more queries than it has candidates"),
    (["method=pebble", "feedback.queries_per_session=0"], r"feedback.queries_per_session must be a positive"),
    (["method=pebble", "reward.ensemble_size=0"], r"reward.ensemble_size must be a positive integer"),
    (["method=surf", "reward.semi_supervised.threshold=2"], r"reward.semi_supervised.threshold must be a number in \[0.5, 1\], got 2"),
    (["method=qpa", "reward.time_crop=60", "reward.time_shift=60"], r"time_crop < segment"),
    (["channels_last=maybe"], r"channels_last must be true or false, got 'maybe'"),
    (["compile=1"], r"compile must be true or false, got 1"),
    (["allow_software_rendering=maybe"], r"allow_software_rendering must be true or false, got 'maybe'"),
    (["method=pebble", "reward.image_shift=-2"], r"reward.image_shift must be an integer >= 0, got -2"),
    (["method=policer", "feedback.segment=600"], r"longer than an episode of cartpole_balance \(500 agent steps\)"),
    # guarded training
    (["on_divergence=ignore"], r"unknown on_divergence 'ignore': choose one of train_on, stop, rollback"),
    (["guard.q_margin=0"], r"guard.q_margin must be a positive number, got 0"),
    (["guard.max_rollbacks=-1"], r"guard.max_rollbacks must be an integer >= 0"),
    (["guard.reward_patience=0"], r"guard.reward_patience must be a positive integer"),
    # numbers that reach an optimiser, a network or a schedule: finite, and in their range
    (["lr=nan"], r"lr must be a positive number, got nan"),
    (["method=pebble", "reward.lr=-1"], r"reward.lr must be a positive number, got -1"),
    (["stddev_clip=inf"], r"stddev_clip must be a positive number, got inf"),
    (["critic_target_tau=1.5"], r"critic_target_tau must be a number in \(0, 1\], got 1.5"),
    (["stddev_schedule='linear(1.0,0.1,0)'"], r"stddev_schedule's duration must be a positive number of steps"),
    (["stddev_schedule='linear(1.0,0.1,-5)'"], r"stddev_schedule's duration must be a positive number of steps"),
    (["stddev_schedule=nan"], r"stddev_schedule must be a positive number or linear.*got nan"),
    (["num_threads=0"], r"num_threads must be a positive integer, got 0"),
    (["reward_bound=nan"], r"reward_bound must be a positive number, got nan"),
    (["method=pebble", "reward.hidden_dim=0"], r"reward.hidden_dim must be a positive integer, got 0"),
    (["method=policer", "cer.reset_layers=4"], r"cer.reset_layers must be at most 3: a Q head and a reward head"),
    (["method=policer", "cer.beta0=nan"], r"cer.beta0 must be a finite number, got nan"),
    (["method=policer", "cer.delta_numerator=0"], r"cer.delta_numerator must be a positive number, got 0"),
    (["method=policer", "cer.max_replay_ratio=0"], r"cer.max_replay_ratio must be a positive integer, got 0"),
    (["method=policer", "sampler.alpha=inf"], r"sampler.alpha must be a non-negative number, got inf"),
    (["method=qpa", "replay_mixing.recent_episodes=0"], r"replay_mixing.recent_episodes must be a positive integer"),
    (["method=surf", "reward.semi_supervised.weight=nan"], r"reward.semi_supervised.weight must be a non-negative number, got nan"),
    (["guard.min_reward_acc=1.5"], r"guard.min_reward_acc must be a number in \[0, 1\], got 1.5"),
    (["task=walker_walk", "paper_wallclock_hours.drqv2=-1"],  # a key with no check as typed: the composed config's
     r"paper_wallclock_hours.drqv2 must be a positive number, got -1"),
    # people in the loop
    (["method=pebble", "teacher.name=human", "teacher.human.port=70000"], r"teacher.human.port must be an integer"),
    (["method=pebble", "teacher.name=human", "teacher.human.clip_size=8"], r"clip_size must be an integer >= 32, got 8"),
    (["method=pebble", "teacher.name=human", "teacher.human.fps=0"], r"teacher.human.fps must be a positive"),
    (["method=pebble", "teacher.name=human", "teacher.human.criteria=walk"], r"criteria must be a list"),
]


def cli(argv):
    """drq-pref-train's own steps in this process (argv rewrite, pre-flight, compose and the wording of its errors,
    the app body), without Hydra's process-wide logging setup: (exit status, stderr)."""
    from drq_pref.foundations.errors import DrqPrefError
    from drq_pref.run.compose import compose

    err = io.StringIO()
    with redirect_stderr(err), redirect_stdout(io.StringIO()):
        try:
            train_cli._run(compose(argv, check=False))  # the trainer checks the composed config
            status = 0
        except DrqPrefError as exc:
            try:
                train_cli._fail(exc)
            except SystemExit as stop:
                status = stop.code
        except SystemExit as stop:
            status = stop.code
    return status, err.getvalue()


@pytest.mark.parametrize("args, pattern", CONFIG_MISTAKES, ids=[" ".join(a) for a, _ in CONFIG_MISTAKES])
def test_config_mistake_is_one_line_and_writes_nothing(tmp_path, args, pattern):
    run_dir = tmp_path / "run"
    # a budget of one frame first, so that a mistake the checks missed fails the test fast instead of training
    status, stderr = cli(["task=cartpole_balance", "num_train_frames=1", "num_eval_episodes=0", *args,
                          f"run_dir={run_dir}", "num_threads=1"])
    lines = stderr.strip().splitlines()
    assert status == 2 and len(lines) == 1, stderr[-2000:]
    assert re.match(r"drq-pref-train: error: ", lines[0]) and re.search(pattern, lines[0]), lines[0]
    assert not run_dir.exists()


@pytest.mark.parametrize("method, settings, pattern", [
    ("drqv2", {"lr": float("nan")}, r"^lr must be a positive number, got nan$"),
    ("policer", {"cer": {"reset_layers": 4}}, r"^cer.reset_layers must be at most 3: "),
    ("drqv2", {"task": "walker_walk", "paper_wallclock_hours": {"drqv2": -1}},  # a dotted key: checked once composed
     r"^paper_wallclock_hours.drqv2 must be a positive number, got -1.0$"),
    ("drqv2", {"task": ["walker_walk", "cheetah_run"]}, r"^task must be a name, e.g. task='walker_walk', got the list \['walker_walk'"),
    (2, {}, r"^method must be a name, e.g. method='policer', got the int 2$"),
])
def test_python_api_refuses_a_setting_before_writing_anything(tmp_path, method, settings, pattern):
    import drq_pref
    from drq_pref.foundations.errors import DrqPrefError

    run_dir = tmp_path / "run"
    settings = {"task": "cartpole_balance", **settings}  # a task or method that is no name: one line too
    with pytest.raises(DrqPrefError, match=pattern):
        drq_pref.train(method=method, run_dir=str(run_dir), num_train_frames=1, num_threads=1, **settings)
    assert not run_dir.exists()


def test_a_run_that_never_checkpointed_is_named_as_such(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "run_info.json").write_text("{}")
    status, stderr = cli(["task=cartpole_balance", "num_train_frames=1", f"run_dir={run_dir}", "num_threads=1"])
    assert status == 2 and "holds a run that stopped before its first checkpoint: delete it" in stderr
    assert [p.name for p in run_dir.iterdir()] == ["run_info.json"]


def test_at_least_thirty_inputs_are_tried():
    assert len(CONFIG_MISTAKES) + 6 >= 30  # + the machine-level cases below


@pytest.mark.parametrize("place", ["/proc/drq_pref_run", "/etc/hostname/run"])
def test_unwritable_run_directory(train_cmd, place):
    one_line_error(run(train_cmd, *TINY, f"run_dir={place}"),
                   rf"(cannot make run_dir {place}: |run_dir {place} is not a folder)")


@pytest.fixture(scope="module")
def finished(tmp_path_factory, train_cmd):
    run_dir = tmp_path_factory.mktemp("bad") / "run"
    out = run(train_cmd, *TINY, "num_train_frames=1000", f"run_dir={run_dir}")
    assert out.returncode == 0, out.stderr[-2000:]
    return run_dir


def snapshot(run_dir):
    """Every file's bytes, but run.lock's: it names whichever trainer last held the run."""
    return {p: p.read_bytes() for p in run_dir.rglob("*") if p.is_file() and p.name != "run.lock"}


@pytest.mark.parametrize("damage", ["truncated state", "truncated frames", "missing meta", "meta without a frame",
                                    "a counter of the wrong type"])
def test_damaged_checkpoint_is_one_line_and_left_alone(finished, tmp_path, train_cmd, damage):
    run_dir = tmp_path / "run"
    shutil.copytree(finished, run_dir)
    ckpt = run_dir / "checkpoint"
    if damage == "truncated state":
        (ckpt / "state.pt").write_bytes((ckpt / "state.pt").read_bytes()[:1000])
    elif damage == "truncated frames":
        (ckpt / "replay_frames.npy").write_bytes((ckpt / "replay_frames.npy").read_bytes()[:5000])
    elif damage == "meta without a frame":
        (ckpt / "meta.json").write_text(json.dumps({"frame": "1000", "step": 125}))
    elif damage == "a counter of the wrong type":
        import torch

        from drq_pref.run.checkpoint import load_data

        state = load_data(ckpt / "state.pt")
        torch.save({**state, "counters": {**state["counters"], "step": "125"}}, ckpt / "state.pt")
    else:
        (ckpt / "meta.json").unlink()
    before = snapshot(run_dir)
    out = run(train_cmd, *TINY, "num_train_frames=2000", f"run_dir={run_dir}", "resume=true")
    pattern = {"missing meta": r"no checkpoint to resume from",
               "meta without a frame": r"meta.json has no frame count",
               "a counter of the wrong type": r"does not fit this run .*counter step is '125'",
               "truncated state": r"state.pt is unreadable, not a zip archive",
               "truncated frames": r"replay_frames.npy declares uint8 .* in a file of 5,000 bytes: refused"}[damage]
    one_line_error(out, pattern)
    assert snapshot(run_dir) == before



def test_a_crafted_checkpoint_runs_nothing(finished, tmp_path, train_cmd):
    """A state.pt holding an object whose unpickling would run a shell command: refused in one line, exit 2,
    the command never runs, the run directory is left as it was."""
    import torch

    run_dir = tmp_path / "run"
    shutil.copytree(finished, run_dir)
    marker = tmp_path / "ran"

    class Payload:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    state = torch.load(run_dir / "checkpoint" / "state.pt", weights_only=False)  # the test's own file
    torch.save({**state, "counters": Payload()}, run_dir / "checkpoint" / "state.pt")
    before = snapshot(run_dir)
    out = run(train_cmd, *TINY, "num_train_frames=2000", f"run_dir={run_dir}", "resume=true")
    one_line_error(out, r"state.pt calls posix.system\('touch .*, which a checkpoint of drq_pref never does .*refused "
                        r"unread, nothing in it was run")
    assert not marker.exists() and snapshot(run_dir) == before


def test_a_torn_log_line_and_an_emptied_run_info_do_not_stop_a_resume(finished, tmp_path, train_cmd):
    """A disk that filled mid-row leaves half a line in train.csv; an older version's crash emptied run_info.json.
    The resume drops the half line, rewrites run_info.json whole, and every row parses."""
    from cli_helpers import rows

    run_dir = tmp_path / "run"
    shutil.copytree(finished, run_dir)
    with open(run_dir / "train.csv", "a") as f:
        f.write("10")  # no newline: the write stopped two digits into the next row's frame
    (run_dir / "run_info.json").write_text("")
    out = run(train_cmd, *TINY, "num_train_frames=2000", f"run_dir={run_dir}", "resume=true")
    assert out.returncode == 0, out.stderr[-2000:]
    train = rows(run_dir / "train.csv")
    assert train and all(r["episode_return"] not in ("", None) for r in train), train
    assert [int(r["frame"]) for r in train] == sorted(int(r["frame"]) for r in train)
    assert [int(r["frame"]) for r in rows(run_dir / "eval.csv")] == [0, 1000, 2000]
    assert json.loads((run_dir / "run_info.json").read_text())["resumes"] == 1


def test_a_directory_with_labels_counts_as_a_run(tmp_path):
    """An old labels/ store left in a directory would hand a fresh run its sessions: refused."""
    run_dir = tmp_path / "run"
    (run_dir / "labels").mkdir(parents=True)
    status, stderr = cli(["task=cartpole_balance", "num_train_frames=1", f"run_dir={run_dir}", "num_threads=1"])
    assert status == 2 and "holds a run that stopped before its first checkpoint" in stderr

def test_full_disk_keeps_the_last_checkpoint(finished, tmp_path, train_cmd):
    """The disk fills up while the next checkpoint is written: one line, the previous checkpoint intact."""
    run_dir = tmp_path / "run"
    shutil.copytree(finished, run_dir)
    hook = tmp_path / "hook"
    hook.mkdir()
    # Simulated: the write of the replay's frames fails after its first 64 kB as a full disk does.
    (hook / "sitecustomize.py").write_text(
        "import errno, numpy\n"
        "_save = numpy.save\n"
        "def save(file, arr, *a, **k):\n"
        "    if arr.dtype == numpy.uint8 and arr.ndim == 4:  # the replay's frames\n"
        "        file.write(b'\\0' * 65536)\n"
        "        raise OSError(errno.ENOSPC, 'No space left on device')\n"
        "    return _save(file, arr, *a, **k)\n"
        "numpy.save = save\n")
    before = json.loads((run_dir / "checkpoint" / "meta.json").read_text())
    old_state = (run_dir / "checkpoint" / "state.pt").read_bytes()
    env = dict(os.environ, PYTHONPATH=f"{hook}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    import subprocess

    out = subprocess.run([*train_cmd, *TINY, "num_train_frames=1100", "num_eval_episodes=0", f"run_dir={run_dir}",
                          "resume=true"],
                         capture_output=True, text=True, env=env, timeout=600)
    one_line_error(out, r"could not write .*replay_frames.npy: No space left on device; the last complete "
                        r"checkpoint in .* is kept")
    assert json.loads((run_dir / "checkpoint" / "meta.json").read_text()) == before
    assert (run_dir / "checkpoint" / "state.pt").read_bytes() == old_state
    assert not (run_dir / "checkpoint.tmp").exists()


def test_hydra_rejects_wrong_types_against_the_settings_schema():
    """Types are Hydra's to check (drq_pref/run/settings.py), for the task and method files as for overrides."""
    from hydra import compose, initialize_config_dir
    from hydra.errors import ConfigCompositionException

    from drq_pref.run.compose import CONFIG_DIR
    from drq_pref.run.settings import register

    register()
    with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):  # Hydra's own compose: its own refusal
        for bad in ("reward.epochs=many", "cer.beta0=high", "feedback.first_session.updates=1.5"):
            with pytest.raises(ConfigCompositionException):
                compose("config", ["method=policer", bad])
        cfg = compose("config", ["method=policer", "reward.epochs=7"])
    assert cfg.reward.epochs == 7 and isinstance(cfg.cer.beta0, float)


def test_good_overrides_pass_the_checks_as_typed():
    """Interpolations, sweeps and quoted schedules are left to Hydra and the composed config's checks."""
    from drq_pref.run.settings import check_overrides

    check_overrides(["lr=${oc.env:DRQ_PREF_TEST_LR,0.001}", "seed=1,2", "hydra/launcher=local",
                     "stddev_schedule='linear(1.0,0.1,500000)'", "teacher.human.criteria=[a,b]", "compile=true"])
