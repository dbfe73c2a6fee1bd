"""``modelgen COMMAND ...`` run from a test as a user runs it, without a new interpreter's start-up.

The suite runs the command line about 130 times; each new interpreter spent 1-2 s of CPU importing
modelgen, SymPy, CasADi and pydantic before the command did anything (about 3 minutes of CPU per
run of the suite). Here each command runs in a process forked from a server process that imported
those modules once and has run nothing else (multiprocessing's forkserver): every command starts
from the same fresh state, in its own process, with its own working folder, environment, file
descriptors and exit status, as ``python -m modelgen.cli`` does. What it cannot change is what an
interpreter reads when it starts (PYTHONPATH, PYTHONHASHSEED: tests of those run a new one) or give
the command a terminal.
"""

from __future__ import annotations

import atexit
import io
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

# what every command imports before it runs (the server imports them once)
PRELOAD = ["modelgen.cli", "modelgen.api", "modelgen.pipeline", "modelgen.codegen", "casadi", "sympy", "jinja2"]

_context: Any = None


def _forkserver() -> Any:
    global _context
    if _context is None:
        _context = mp.get_context("forkserver")
        _context.set_forkserver_preload(PRELOAD)
    return _context


def _run(args: list[str], cwd: str, env: dict[str, str], out: str, err: str) -> None:
    """The child: the command's own folder, environment and standard streams, then modelgen's
    entry point; its exit status is the process's."""
    os.chdir(cwd)
    os.environ.clear()
    os.environ.update(env)
    for fd, path, flags in ((0, os.devnull, os.O_RDONLY), (1, out, os.O_WRONLY), (2, err, os.O_WRONLY)):
        opened = os.open(path, flags)
        os.dup2(opened, fd)
        os.close(opened)
    sys.stdin = io.TextIOWrapper(io.FileIO(0, "r", closefd=False))
    sys.stdout = io.TextIOWrapper(io.FileIO(1, "w", closefd=False), write_through=False)
    sys.stderr = io.TextIOWrapper(io.FileIO(2, "w", closefd=False), errors="backslashreplace", line_buffering=True)
    sys.argv = [str(Path(sys.prefix) / "bin" / "modelgen"), *args]
    from modelgen.cli import main

    code: Any = 0
    try:
        main(args=args, prog_name="modelgen")
    except SystemExit as exc:
        code = exc.code
    if code is not None and not isinstance(code, int):
        print(code, file=sys.stderr)
        code = 1
    atexit._run_exitfuncs()  # what an interpreter's exit would run (multiprocessing's children skip it)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code or 0)


def run_modelgen(
    *args: str, cwd: str | Path | None = None, env: dict[str, str] | None = None, timeout: float = 900
) -> subprocess.CompletedProcess:
    """``modelgen *args`` in ``cwd`` with ``env`` (default: this process's): its exit status and
    what it wrote to standard output and error, as ``subprocess.run(..., capture_output=True,
    text=True)`` gives them."""
    args = [str(a) for a in args]
    for fixed in ("PYTHONPATH", "PYTHONHASHSEED"):  # read when the server's interpreter started
        if env is not None and env.get(fixed) != os.environ.get(fixed):
            raise ValueError(f"run_modelgen cannot change {fixed}: run a new interpreter (subprocess.run)")
    with tempfile.TemporaryDirectory(prefix="modelgen-cli-") as folder:
        out, err = os.path.join(folder, "stdout"), os.path.join(folder, "stderr")
        for path in (out, err):
            open(path, "wb").close()
        child = _forkserver().Process(
            target=_run, args=(args, str(cwd or os.getcwd()), dict(os.environ if env is None else env), out, err)
        )
        child.start()
        child.join(timeout)
        if child.is_alive():
            child.kill()
            child.join()
            raise subprocess.TimeoutExpired(["modelgen", *args], timeout)
        read = [Path(p).read_text(errors="replace") for p in (out, err)]
    return subprocess.CompletedProcess(["modelgen", *args], child.exitcode, read[0], read[1])


def modelgen_succeeds(*args: str, cwd: str | Path | None = None, timeout: float = 900) -> subprocess.CompletedProcess:
    """:func:`run_modelgen` that must exit 0; the failure shows the command and the ends of its
    standard output and error."""
    proc = run_modelgen(*args, cwd=cwd, timeout=timeout)
    assert proc.returncode == 0, f"modelgen {' '.join(args)}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc
