"""`drq-pref-train`: the Hydra app that trains one run, e.g. `drq-pref-train task=walker_walk method=drqv2 seed=1`.

Its words are rewritten and checked as every composition's are (`drq_pref/run/compose.py`) before Hydra sees
them; `--help-settings` lists every key with its default, range and meaning.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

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

        from drq_pref.foundations.folder import Folder

        with Folder.open(run_dir, what="run_dir") as folder:
            name = f"attempt-before-{time.strftime('%Y%m%d-%H%M%S')}"
            with folder.sub(name, create=True) as aside:
                for entry in folder.names():
                    if not entry.startswith("attempt-before-"):
                        folder.move_into(entry, aside)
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


HELP = """Train one run, or a sweep of them: a DrQ-v2 agent from pixels, on the task's reward (method=drqv2) or
on a reward learned from preferences over clip pairs (pebble, surf, qpa, policer). Settings are words KEY=VALUE;
every one is optional.

Settings most runs name:
  task=NAME            a task with settings of its own: {tasks};
                       any other DMC or Meta-World v3 task (hopper_hop, drawer_open), gym:ENV_ID, or
                       module.path:factory, your own (default walker_walk)
  method=NAME          {methods} (default drqv2)
  preset=quick         a whole run in about a minute on a CPU, to see that everything works
  seed=N               the run's seed (default 1)
  run_dir=PATH         where the run is written (default runs/TASK/METHOD/seed_SEED)
  teacher.name=human   people label the clips in a browser instead of the scripted teacher
  resume=true          carry on a stopped or crashed run from its last checkpoint

Other words:
  --help-settings      every setting with its default, range and meaning
  -m KEY=A,B ...       a sweep: one run per combination (hydra/launcher=slurm sends them to SLURM)
  --cfg job            print the composed settings without training

Examples:
  drq-pref-train preset=quick method=pebble
  drq-pref-train task=walker_walk method=policer seed=2
  drq-pref-train task=walker_walk method=policer seed=2 resume=true
  drq-pref-train -m task=walker_walk,cheetah_run method=drqv2,policer seed=1,2,3
"""


def usage() -> str:
    """drq-pref-train's own help: the tasks and methods named are the ones its configs hold (a task's base file,
    which needs task_name, is not a task)."""
    from drq_pref.run.compose import CONFIG_DIR

    tasks = sorted(p.stem for p in (CONFIG_DIR / "task").glob("*.yaml") if "task_name: ???" not in p.read_text()
                   and p.stem != "custom")
    methods = sorted(p.stem for p in (CONFIG_DIR / "method").glob("*.yaml"))
    return ("usage: drq-pref-train [KEY=VALUE ...] [--help-settings] [-m] [--cfg job]\n\n"
            + HELP.format(tasks=", ".join(tasks), methods=", ".join(methods)))


def main() -> None:
    from drq_pref.foundations.errors import DrqPrefError

    from drq_pref.foundations.preemption import EXIT_STATUS, StoppedWhileStarting, stop_cleanly_while_starting

    stop_cleanly_while_starting()
    try:
        if {"-h", "--help"} & set(sys.argv[1:]):
            print(usage(), end="")
            return
        if "--help-settings" in sys.argv[1:]:
            from drq_pref.run.settings_help import describe

            words = [w for w in sys.argv[1:] if w != "--help-settings"]
            print(describe(words or None))
            return
        from drq_pref.run.compose import CONFIG_DIR, composition_error, preflight, rewrite_task

        sys.argv = [sys.argv[0], *rewrite_task(sys.argv[1:])]
        preflight(sys.argv[1:])
        import hydra
        from hydra.errors import HydraException
        from omegaconf.errors import OmegaConfBaseException

        from drq_pref.run.settings import register

        register()
        os.environ.setdefault("HYDRA_FULL_ERROR", "1")  # Hydra's errors reach this function, to be worded once
        app = hydra.main(config_path=str(CONFIG_DIR), config_name="config", version_base="1.3")(_run)
        try:
            app()
        except (HydraException, OmegaConfBaseException) as exc:
            if _composed:
                raise
            _fail(composition_error(exc))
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
