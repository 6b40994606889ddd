"""One way to compose a run: the words of a command line (`task=walker_walk method=pebble seed=2 ...`) -> its
checked config. `drq_pref.compose` and `train`, `drq-pref-wallclock`, the scripts and the tests call `compose`;
`drq-pref-train` hands the same words, rewritten and checked by the same `rewrite_task` and `preflight`, to
Hydra's own app (which sweeps and launches them), and its trainer runs `validate` on what Hydra composes.

`task=<name>` takes a file from configs/task/ when there is one; any other DMC or Meta-World task name is
rewritten to the generic `task=dmc task_name=<name>` (or `metaworld`), and your own task (`task=gym:ID`,
`task=module.path:factory`) to `task=custom task_name=...`. `env_kwargs=...` holds keys of the user's own
(keyword arguments of an environment), which Hydra adds only when forced (`++`).
"""
from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any

from drq_pref.foundations.errors import DrqPrefError

TASK_FILES = {"gym": "custom", "factory": "custom"}  # the task file of each kind of task without one of its own
CONFIG_DIR = Path(os.environ.get("DRQ_PREF_CONFIG_DIR", Path(__file__).resolve().parents[2] / "configs"))


def rewrite_task(argv: list[str]) -> list[str]:
    """The words with each task named as Hydra finds its file (and `env_kwargs` forced in)."""
    out = []
    for arg in argv:
        if arg.startswith("env_kwargs"):  # a mapping of the user's own keys: Hydra adds them only with '++'
            out.append(f"++{arg}")
            continue
        unknown = [m for m in arg[7:].split(",") if not has_file("method", m)]
        if arg.startswith("method=") and unknown:
            names = sorted(p.stem for p in (CONFIG_DIR / "method").glob("*.yaml"))
            raise DrqPrefError(f"unknown method {unknown[0]!r}: choose one of {', '.join(names)}")
        if arg.startswith("task=") and "," in arg:  # a sweep over tasks: each needs a file of its own
            missing = [t for t in arg[5:].split(",") if not has_file("task", t)]
            if missing:
                raise DrqPrefError(f"a sweep over tasks takes tasks with a file in {CONFIG_DIR / 'task'}; add "
                                   f"one for {', '.join(missing)} (copy dmc.yaml or metaworld.yaml, set task_name)")
            out.append(arg)
        elif arg.startswith("task=") and not has_file("task", arg[5:]):
            from drq_pref.envs import resolve_task

            suite, _ = resolve_task(arg[5:])  # an unknown name stops here with the list of valid ones
            out += [f"task={TASK_FILES.get(suite, suite)}", f"task_name={arg[5:]}"]
        else:
            out.append(arg)
    return out


def has_file(group: str, name: str) -> bool:
    """A file of configs/<group>/ by that name: a plain name, never a path Hydra would follow out of the folder."""
    return re.fullmatch(r"[A-Za-z0-9_-]+", name) is not None and (CONFIG_DIR / group / f"{name}.yaml").is_file()


def preflight(overrides: list[str]) -> None:
    """Refuse, in one line, what Hydra would accept or word at length: adding or deleting keys, and values
    outside their range (on the values as typed, before any run directory exists)."""
    from drq_pref.run.settings import check_overrides

    if not (CONFIG_DIR / "config.yaml").exists():
        raise DrqPrefError(f"config directory {CONFIG_DIR} not found; set DRQ_PREF_CONFIG_DIR to the repo's configs/")
    if any(a in ("-m", "--multirun") for a in overrides):
        _no_secret_in_a_sweep(overrides)
    if any(a.startswith("-") for a in overrides):
        return  # sweeps and Hydra's own flags (--cfg, --help) go to Hydra as they are
    plain = [a for a in overrides if not a.startswith(("hydra.", "hydra/", "~hydra", "+hydra"))]
    for arg in plain:
        if arg.startswith("++env_kwargs"):
            continue
        if arg.startswith("+"):
            raise DrqPrefError(f"{arg!r} adds a key the trainer does not read; set an existing key without '+' "
                               f"(drq-pref-train --help-settings lists them)")
        if arg.startswith("~"):
            raise DrqPrefError(f"{arg!r} deletes a key the trainer needs; set it to another value instead")
    check_overrides(plain)


def _no_secret_in_a_sweep(overrides: list[str]) -> None:
    """Hydra saves a sweep's every override in plain text (multirun.yaml, beside the runs it travels with): a
    secret setting is refused there unless it names an environment variable, which is saved as its name."""
    from drq_pref.run.settings import all_keys

    secret = {k.name for k in all_keys().values() if k.secret}
    for arg in overrides:
        key, _, value = arg.lstrip("+~").partition("=")
        if key in secret and value and not value.strip("'\"").startswith("${oc.env:"):
            raise DrqPrefError(f"{key} given to a sweep would be saved in plain text in its multirun.yaml: give "
                               f"it as {key}='${{oc.env:NAME}}', with NAME set in the environment")


def composition_error(exc: Exception) -> Exception:
    """Hydra's report of a config it could not compose (an unknown key, a malformed or mistyped value), as
    one line."""
    text = str(exc).strip()
    unknown = re.search(r"Could not override '([^']+)'", text) or re.search(r"Key '([^']+)' not in", text)
    if unknown:
        return DrqPrefError(f"unknown config key {unknown.group(1)!r} (drq-pref-train --help-settings lists the "
                            f"keys)")
    return DrqPrefError(f"bad override: {text.splitlines()[0] if text else type(exc).__name__}")


def compose(overrides: list[str], check: bool = True) -> Any:
    """The run's config, as `drq-pref-train <overrides>` composes it, every key and rule checked (`check=False`:
    composed only, for a caller that changes it before the trainer checks it)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from drq_pref.run.settings import register, validate

    args = rewrite_task(list(overrides))
    preflight(args)
    register()
    try:
        with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):
            cfg = hydra_compose("config", args)
    except (HydraException, OmegaConfBaseException) as exc:
        raise composition_error(exc) from None
    if check:
        validate(cfg)
    return cfg
