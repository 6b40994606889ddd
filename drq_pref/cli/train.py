"""`drq-pref-train`: the Hydra app that trains one run, e.g. `drq-pref-train task=walker_walk method=drqv2 seed=1`.

`task=<name>` takes a file from configs/task/ when there is one; any other DMC or Meta-World task name is
rewritten to the generic `task=dmc task_name=<name>` (or `metaworld`) before Hydra sees it, and your own task
(`task=gym:ID`, `task=module.path:factory`) to `task=custom task_name=...`. `env_kwargs=...` holds
keys of the user's own (keyword arguments of an environment), which Hydra adds only when forced (`++`).
"""
from __future__ import annotations

import os
import re
import sys
from pathlib import Path

TASK_FILES = {"gym": "custom", "factory": "custom"}  # the task file of each kind of task without one of its own
CONFIG_DIR = Path(os.environ.get("DRQ_PREF_CONFIG_DIR", Path(__file__).resolve().parents[2] / "configs"))


def _rewrite_task(argv: list[str]) -> list[str]:
    from drq_pref.foundations.errors import DrqPrefError

    out = []
    for arg in argv:
        if arg.startswith("env_kwargs"):  # a mapping of the user's own keys: Hydra adds them only with '++'
            out.append(f"++{arg}")
            continue
        unknown = [m for m in arg[7:].split(",") if not _has_file("method", m)]
        if arg.startswith("method=") and unknown:
            names = sorted(p.stem for p in (CONFIG_DIR / "method").glob("*.yaml"))
            raise DrqPrefError(f"unknown method {unknown[0]!r}: choose one of {', '.join(names)}")
        if arg.startswith("task=") and "," in arg:  # a sweep over tasks: each needs a file of its own
            missing = [t for t in arg[5:].split(",") if not _has_file("task", t)]
            if missing:
                raise DrqPrefError(f"a sweep over tasks takes tasks with a file in {CONFIG_DIR / 'task'}; add "
                                   f"one for {', '.join(missing)} (copy dmc.yaml or metaworld.yaml, set task_name)")
            out.append(arg)
        elif arg.startswith("task=") and not _has_file("task", arg[5:]):
            from drq_pref.envs import resolve_task

            suite, _ = resolve_task(arg[5:])  # an unknown name stops here with the list of valid ones
            out += [f"task={TASK_FILES.get(suite, suite)}", f"task_name={arg[5:]}"]
        else:
            out.append(arg)
    return out


def _has_file(group: str, name: str) -> bool:
    """A file of configs/<group>/ by that name: a plain name, never a path Hydra would follow out of the folder."""
    return re.fullmatch(r"[A-Za-z0-9_-]+", name) is not None and (CONFIG_DIR / group / f"{name}.yaml").is_file()


def _preflight(overrides: list[str]) -> None:
    """Refuse, in one line, what Hydra would accept or word at length: adding or deleting keys, and values
    outside their range (on the values as typed, before any run directory exists)."""
    from drq_pref.run.config import check_overrides
    from drq_pref.foundations.errors import DrqPrefError

    if any(a in ("-m", "--multirun") or a.startswith("-") for a in overrides):
        return  # sweeps and Hydra's own flags (--cfg, --help) go to Hydra as they are
    plain = [a for a in overrides if not a.startswith(("hydra.", "hydra/", "~hydra", "+hydra"))]
    for arg in plain:
        if arg.startswith("++env_kwargs"):
            continue
        if arg.startswith("+"):
            raise DrqPrefError(f"{arg!r} adds a key the trainer does not read; set an existing key without '+' "
                               f"(drq-pref-train --cfg job lists them)")
        if arg.startswith("~"):
            raise DrqPrefError(f"{arg!r} deletes a key the trainer needs; set it to another value instead")
    check_overrides(plain)


def _composition_error(exc: Exception) -> Exception:
    """Hydra's report of a config it could not compose (an unknown key, a malformed or mistyped value), as
    one line."""
    import re

    from drq_pref.foundations.errors import DrqPrefError

    text = str(exc).strip()
    unknown = re.search(r"Could not override '([^']+)'", text) or re.search(r"Key '([^']+)' not in", text)
    if unknown:
        return DrqPrefError(f"unknown config key {unknown.group(1)!r} (drq-pref-train --cfg job lists the keys)")
    return DrqPrefError(f"bad override: {text.splitlines()[0] if text else type(exc).__name__}")


class JobFailed(Exception):
    """One run of a sweep failed: the sweep's other runs go on (Hydra records it and reports it at the end)."""


def _fail(exc: Exception) -> None:
    from drq_pref.foundations.errors import exit_with_error

    if _in_sweep():
        print(f"drq-pref-train: error: {exc}", file=sys.stderr)
        raise JobFailed(str(exc)) from None  # a SystemExit would end every run still to come
    exit_with_error("drq-pref-train", exc)  # SystemExit passes through Hydra, which would report an Exception


def _in_sweep() -> bool:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def _sweep_job(cfg) -> bool:
    """Where the run writes: `run_dir` when given; else Hydra's output directory for a single run whose
    `hydra.run.dir` was set, and a sweep (-m) job's own directory. A sweep job that SLURM requeued after
    pre-emption resumes from the checkpoint its first attempt wrote there. False: the run is already done."""
    from hydra.core.hydra_config import HydraConfig

    from drq_pref.run import checkpoint

    if not HydraConfig.initialized():  # composed by hand (tests, scripts): run_dir is what it says
        return True
    hydra_cfg = HydraConfig.get()
    given = {override.split("=", 1)[0] for override in hydra_cfg.overrides.task}
    if not _in_sweep():
        if "run_dir" not in given and any(o.startswith("hydra.run.dir=") for o in hydra_cfg.overrides.hydra):
            cfg.run_dir = hydra_cfg.runtime.output_dir
        return True
    if "run_dir" not in given:
        cfg.run_dir = hydra_cfg.runtime.output_dir
    run_dir = Path(cfg.run_dir)
    if "resume" in given:
        return True
    found = checkpoint.find(run_dir)
    if found is not None:
        if checkpoint.read_meta(found)["frame"] >= cfg.num_train_frames:
            print(f"drq-pref-train: {run_dir} has already finished", file=sys.stderr)
            return False  # a sweep started again, or a job requeued after its end: nothing left to train
        cfg.resume = True
    elif run_dir.is_dir() and any(run_dir.iterdir()):
        # requeued before its first checkpoint: start again, keeping the first attempt's files aside
        import time

        aside = run_dir / f"attempt-before-{time.strftime('%Y%m%d-%H%M%S')}"
        aside.mkdir()
        for path in list(run_dir.iterdir()):
            if path != aside and not path.name.startswith("attempt-before-"):
                path.rename(aside / path.name)
    return True


_composed = False  # set once Hydra hands over a config: errors after that are the run's, not the command line's


def _run(cfg) -> None:
    global _composed
    _composed = True
    from drq_pref.foundations.errors import DrqPrefError
    from drq_pref.foundations.preemption import EXIT_STATUS, RunStopped, StoppedWhileStarting
    from drq_pref.run.trainer import Trainer

    try:
        if not _sweep_job(cfg):
            return
        result = Trainer(cfg).train()
    except DrqPrefError as exc:
        _fail(exc)
    except (RunStopped, StoppedWhileStarting) as stop:
        print(f"drq-pref-train: {stop}", file=sys.stderr)
        sys.exit(EXIT_STATUS)
    except OSError as exc:  # a full disk, a directory gone read-only: the last complete checkpoint is kept
        where = f" {exc.filename}" if exc.filename else ""
        _fail(DrqPrefError(f"could not write{where}: {exc.strerror or exc}; the last complete checkpoint in "
                           f"{cfg.run_dir} is kept, resume=true continues from it once there is room"))
    if result:
        print(f"final eval at frame {result['frame']}: return {result['episode_return']:.1f}"
              + (f", success {result['success']:.2f}" if result.get("success") is not None else ""))


def main() -> None:
    from drq_pref.foundations.errors import DrqPrefError

    from drq_pref.foundations.preemption import EXIT_STATUS, StoppedWhileStarting, stop_cleanly_while_starting

    stop_cleanly_while_starting()
    try:
        sys.argv = [sys.argv[0], *_rewrite_task(sys.argv[1:])]
        if not (CONFIG_DIR / "config.yaml").exists():
            raise DrqPrefError(f"config directory {CONFIG_DIR} not found; set DRQ_PREF_CONFIG_DIR to the repo's configs/")
        _preflight(sys.argv[1:])
        import hydra
        from hydra.errors import HydraException
        from omegaconf.errors import OmegaConfBaseException

        os.environ.setdefault("HYDRA_FULL_ERROR", "1")  # Hydra's errors reach this function, to be worded once
        app = hydra.main(config_path=str(CONFIG_DIR), config_name="config", version_base="1.3")(_run)
        try:
            app()
        except (HydraException, OmegaConfBaseException) as exc:
            if _composed:
                raise
            _fail(_composition_error(exc))
        except JobFailed:  # each failed run has printed its own line
            print("drq-pref-train: the sweep ended with failed runs (their errors are above)", file=sys.stderr)
            sys.exit(1)
    except DrqPrefError as exc:
        _fail(exc)
    except StoppedWhileStarting as stop:
        print(f"drq-pref-train: {stop}", file=sys.stderr)
        sys.exit(EXIT_STATUS)
    except KeyboardInterrupt:
        print("drq-pref-train: interrupted; resume with the same command and resume=true", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    main()
