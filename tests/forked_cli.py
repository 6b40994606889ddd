"""drq-pref-* commands as processes of their own, forked from one that has already imported torch.

Every training process spends about 5 s of a 2-core machine importing torch and torch._dynamo (which the first
optimizer step imports) before it does anything; over the suite's hundred-odd commands that was a third of its
time. A forkserver (one per test worker) imports them once; each command is a fresh fork of it, with its own
argv, environment, working directory, stdin, output and exit status, and runs the console script's own entry
point as `sys.exit(main())` would. Nothing else is preloaded: dm_control opens its EGL display when imported,
and that display is each command's own. Tests that send signals or read the real console scripts use
`subprocess` directly.

A forked command's result carries `peak_rss_kb`, the command's own peak resident memory (getrusage of the fork
as it leaves): what a test of a refused memory bomb compares with the same command refusing something small,
since a fork starts out holding the forkserver's pages.
"""
from __future__ import annotations

import atexit
import importlib
import multiprocessing
import os
import runpy
import subprocess
import sys
import tempfile
from importlib.metadata import entry_points
from pathlib import Path

PRELOAD = ["torch", "torch._dynamo", "hydra", "omegaconf", "numpy"]
_context = None


def _forkserver():
    global _context
    if _context is None:
        _context = multiprocessing.get_context("forkserver")
        _context.set_forkserver_preload(PRELOAD)
    return _context


def entry_point(cmd: list[str]) -> str | None:
    """'module:function' of a console script (its path or name), or of `python -m module`; None otherwise."""
    if len(cmd) >= 3 and cmd[0] == sys.executable and cmd[1] == "-m":
        return f"{cmd[2]}:__main__"
    found = entry_points(group="console_scripts", name=Path(cmd[0]).name)
    return next(iter(found)).value if found and Path(cmd[0]).parent == Path(sys.executable).parent else None


def _fresh_path() -> list[str]:
    """sys.path of an interpreter started with no PYTHONPATH, less its first entry (the script's folder)."""
    global _path
    if _path is None:
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        shown = subprocess.run([sys.executable, "-c", "import sys; print(repr(sys.path[1:]))"], env=env,
                               capture_output=True, text=True, check=True)
        _path = eval(shown.stdout)
    return _path


_path: list[str] | None = None


def _command(entry: str, argv: list[str], cwd: str | None, env: dict[str, str], out: str, err: str,
             path: list[str], rss: str) -> None:
    os.environ.clear()
    os.environ.update(env)
    if cwd is not None:
        os.chdir(cwd)
    # as the interpreter would set it: the script's folder (the working directory for -m), then PYTHONPATH
    first = os.getcwd() if entry.endswith(":__main__") else str(Path(argv[0]).parent)
    sys.path[:] = [first, *filter(None, env.get("PYTHONPATH", "").split(os.pathsep)), *path]
    for fd, path in ((1, out), (2, err)):
        target = os.open(path, os.O_WRONLY | os.O_TRUNC)
        os.dup2(target, fd)
        os.close(target)
    sys.stdout = open(1, "w", closefd=False)
    sys.stderr = open(2, "w", closefd=False)
    sys.argv = argv
    module, function = entry.split(":")
    try:
        if function == "__main__":
            runpy.run_module(module, run_name="__main__", alter_sys=True)
        else:
            sys.exit(getattr(importlib.import_module(module), function)())
    finally:  # a forked process leaves by os._exit: what the interpreter's exit would run, run here
        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
        import resource

        Path(rss).write_text(str(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss))


def run(cmd: list[str], *, timeout: float | None = None, cwd=None, env=None, capture_output: bool = True,
        text: bool = True) -> subprocess.CompletedProcess:
    """subprocess.run(cmd, capture_output=True, text=True, ...), forked where cmd is a drq-pref command."""
    assert capture_output and text, "forked commands hand back their output as text"
    entry = entry_point(cmd)
    if entry is None:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=cwd, env=env)
    with tempfile.TemporaryDirectory() as tmp:
        out, err, rss = Path(tmp, "stdout"), Path(tmp, "stderr"), Path(tmp, "rss")
        out.touch()
        err.touch()
        argv = [cmd[2] if entry.endswith(":__main__") else cmd[0],
                *cmd[3 if entry.endswith(":__main__") else 1:]]
        child = _forkserver().Process(target=_command, args=(
            entry, argv, None if cwd is None else str(cwd), dict(os.environ if env is None else env), str(out),
            str(err), _fresh_path(), str(rss)))
        child.start()
        child.join(timeout)
        if child.is_alive():
            child.kill()
            child.join()
            raise subprocess.TimeoutExpired(cmd, timeout, out.read_text(), err.read_text())
        done = subprocess.CompletedProcess(cmd, child.exitcode, out.read_text(), err.read_text())
        done.peak_rss_kb = int(rss.read_text()) if rss.exists() and rss.read_text() else None
        return done
