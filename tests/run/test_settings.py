"""Every setting has one home (its part's section): a type, a one-line meaning, and a range that refuses a value
outside it in one line before anything is written, or a stated reason why any value is fine."""
import subprocess
import sys

import pytest

from drq_pref.cli.api import hydra_value
from drq_pref.foundations.errors import DrqPrefError
from drq_pref.run.compose import compose
from drq_pref.run.settings import all_keys, describe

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
