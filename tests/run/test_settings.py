"""Every setting has one home (its part's section): a type, a one-line meaning, and a range that refuses a value
outside it in one line before anything is written, or a stated reason why any value is fine."""
import subprocess
import sys

import pytest

from drq_pref.cli.api import hydra_value
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.run.compose import compose
from drq_pref.run.settings import all_keys
from drq_pref.run.settings_help import describe

KEYS = list(all_keys().values())


def test_every_key_has_a_type_a_one_line_meaning_and_a_range_or_a_reason():
    assert len(KEYS) > 100
    for key in KEYS:
        assert key.type is not None, key.name
        assert key.doc and "\n" not in key.doc and len(key.doc) < 200, key.name
        assert (key.check is None) != (key.any_value is None), f"{key.name}: a check or a reason, one of the two"


@pytest.mark.parametrize("key", [k for k in KEYS if k.check is not None], ids=lambda k: k.name)
def test_a_value_outside_a_keys_range_is_refused_at_composition_in_one_line(key, tmp_path):
    run_dir = tmp_path / "run"
    with pytest.raises(DrqPrefError) as refused:
        compose(["task=cartpole_balance", f"{key.name}={hydra_value(key.check.refuses)}", f"run_dir={run_dir}"])
    message = str(refused.value)
    assert "\n" not in message, message
    assert key.name.rsplit(".", 1)[-1] in message or key.name == "task_name", message  # names what it refuses
    assert not run_dir.exists()


TASK_SET = {"task_name", "reward.time_shift", "reward.time_crop", "stddev_schedule", "teacher.human.criteria"}


def test_the_defaults_are_what_a_task_without_changes_composes_and_pass_every_check():
    """configs/ holds only changes: the DMC base task and drqv2 leave every other key at its section's default."""
    from omegaconf import OmegaConf

    cfg = OmegaConf.to_container(compose(["task=cartpole_balance"]), resolve=False)  # every key and rule checked
    for key in KEYS:
        value = cfg
        for name in key.name.split("."):
            value = value[name]
        assert value == key.default or key.name in TASK_SET, key.name


def test_the_key_list_prints_from_the_command_line():
    out = subprocess.run([sys.executable, "-m", "drq_pref.cli.train", "--help-settings"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == describe().strip()
    for key in KEYS:
        assert f"\n{key.name} = " in "\n" + out.stdout, key.name
    assert "cer.scope = heads  (str; heads | critic)" in out.stdout


def test_a_secret_setting_is_never_written_where_the_run_records_its_settings(tmp_path, train_cmd):
    """The label service's token given on the command line: in none of the run's files (run_info.json travels
    with the run, readable by whoever it is handed to), though the run itself had it."""
    from cli_helpers import run
    from tiny_runs import TINY

    from drq_pref.run.settings import recorded

    secret = "s3cret-token-xyz"
    assert [k.name for k in all_keys().values() if k.secret] == ["teacher.human.token"]
    cfg = compose([*TINY, "method=drqv2", f"teacher.human.token={secret}", f"run_dir={tmp_path}"], check=False)
    assert cfg.teacher.human.token == secret and recorded(cfg)["teacher"]["human"]["token"] is None
    out = run(train_cmd, *TINY, "method=drqv2", "num_train_frames=1000", f"teacher.human.token={secret}",
              f"run_dir={tmp_path / 'run'}")
    assert out.returncode == 0, out.stderr[-2000:]
    files = [p for p in (tmp_path / "run").rglob("*") if p.is_file()]
    assert files and not [p for p in files if secret.encode() in p.read_bytes()]


def test_a_sweep_takes_a_secret_only_from_the_environment(tmp_path, train_cmd):
    """Hydra saves a sweep's overrides in multirun.yaml, beside the runs: a token typed there is refused in one line
    before anything is written; named as an environment variable it reaches the run and no file of the sweep."""
    import os

    from cli_helpers import one_line_error, run
    from tiny_runs import TINY

    secret = "s3cret-token-xyz"
    sweep = tmp_path / "sweep"
    out = run(train_cmd, "-m", *TINY, "method=drqv2", f"teacher.human.token={secret}", f"hydra.sweep.dir={sweep}")
    one_line_error(out, r"teacher\.human\.token given to a sweep would be saved in plain text in its multirun\.yaml")
    assert not sweep.exists()
    out = run(train_cmd, "-m", *TINY, "method=drqv2", "num_train_frames=500", "num_eval_episodes=0",
              "teacher.human.token=${oc.env:DRQ_PREF_TEST_TOKEN}", f"hydra.sweep.dir={sweep}",
              env=dict(os.environ, DRQ_PREF_TEST_TOKEN=secret))
    assert out.returncode == 0, out.stderr[-2000:]
    files = [p for p in sweep.rglob("*") if p.is_file()]
    assert (sweep / "multirun.yaml") in files and not [p for p in files if secret.encode() in p.read_bytes()]


def test_the_listing_says_who_changes_a_key_and_shows_no_placeholder():
    """The plain listing: each key's own default, the task files and methods that change it (batch_size 256,
    Walker 512), a derived value as what it is made of and comes to, nothing shown as ???, {} or ${...}, every
    entry on its two lines (the key, its meaning)."""
    text = describe()
    lines = {line.split(" = ", 1)[0]: line for line in text.splitlines() if " = " in line and not line[0].isspace()}
    assert "changed by walker_walk: 512" in lines["batch_size"] and lines["batch_size"].startswith("batch_size = 256")
    assert "qpa: 1" in lines["reward.ensemble_size"]
    assert lines["cer.delta"].startswith("cer.delta = cer.delta_numerator / |A|") and ": 5.0 on walker_walk" in \
        lines["cer.delta"]  # 30 / 6 actions
    assert lines["task_name"].startswith("task_name = the task's")
    assert not [line for line in text.splitlines() if "???" in line or "${" in line or " = {}" in line]
    entries = [line for line in text.splitlines() if line and not line.startswith(("[", "    "))]
    assert len(entries) == len(KEYS)


def test_the_listing_of_one_run_gives_its_values_and_what_set_them(train_cmd):
    from cli_helpers import run

    out = run(train_cmd, "--help-settings", "task=walker_walk", "method=policer", "preset=quick", "seed=3")
    assert out.returncode == 0, out.stderr
    lines = {line.split(" = ", 1)[0]: line for line in out.stdout.splitlines() if " = " in line}
    assert lines["nstep"] == "nstep = 1  (set by the task walker_walk)"
    assert lines["sampler.name"] == "sampler.name = pls  (set by the method policer)"
    assert lines["batch_size"] == "batch_size = 16  (set by the preset quick)"
    assert lines["seed"] == "seed = 3  (set by you)" and lines["discount"] == "discount = 0.99  (default)"
    assert lines["cer.delta"].endswith(": 5.0  (derived)")
