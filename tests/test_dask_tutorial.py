"""Issue 26's tutorial "running a study on a Dask cluster": docs/tutorials/dask-cluster.md run as
written. Its first two commands (the scheduler and the workers) run in the background, as in their
own terminals; the others in order. `dask X` is run as `python -m distributed.cli.dask_X`, the
same program, so that it is this environment's."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

from codegen_support import tutorial_page

TUTORIAL = Path(__file__).resolve().parents[1] / "docs" / "tutorials" / "dask-cluster.md"


def _wait_for_port(host: str, port: int, seconds: float = 60.0) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        with socket.socket() as s:
            if s.connect_ex((host, port)) == 0:
                return
        time.sleep(0.2)
    raise AssertionError(f"nothing listens on {host}:{port} after {seconds} s")


def test_the_tutorial_runs_a_study_on_a_scheduler_and_workers_resumes_it_and_reports_it(tmp_path):
    files, commands = tutorial_page(TUTORIAL)
    assert files == {}
    assert [c[:2] for c in commands] == [
        ["dask", "scheduler"],
        ["dask", "worker"],
        ["modelgen", "montecarlo"],
        ["modelgen", "montecarlo"],
        ["modelgen", "report"],
    ]
    assert commands[2] == commands[3]  # the resumption is the same command
    background = []
    try:
        for c in commands[:2]:
            # each in its own terminal, and so its own folder: a worker does not share the client's
            # working folder (the store's path reaches it absolute)
            terminal = tmp_path / f"terminal_{c[1]}"
            terminal.mkdir()
            log = open(tmp_path / f"{c[1]}.log", "w")  # noqa: SIM115 - closed with the process
            background.append(
                subprocess.Popen(
                    [sys.executable, "-m", f"distributed.cli.dask_{c[1]}", *c[2:]], cwd=terminal, stdout=log,
                    stderr=subprocess.STDOUT, start_new_session=True,
                )
            )  # fmt: skip
            if c[1] == "scheduler":
                _wait_for_port("127.0.0.1", 8786)
        out = []
        for c in commands[2:]:
            proc = subprocess.run(
                [sys.executable, "-m", "modelgen.cli", *c[1:]], cwd=tmp_path, capture_output=True, text=True,
                timeout=600, env={**os.environ},
            )  # fmt: skip
            assert proc.returncode == 0, f"{c}:\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
            out.append(proc)
    finally:
        for p in background:
            os.killpg(p.pid, signal.SIGINT)
        for p in background:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
    first, again, report = out
    assert "16 runs computed, 0 reused from runs" in first.stdout, first.stdout
    assert "0 runs computed, 16 reused from runs" in again.stdout, again.stdout
    # the workers ran them: the scheduler saw two workers (the client did not run them itself)
    assert (tmp_path / "worker.log").read_text().count("Registered to:") == 2
    record = json.loads((tmp_path / "build" / "planar2" / "studies" / "montecarlo.json").read_text())
    assert record["kind"] == "montecarlo" and record["engine"] == "c" and (record["ran"], record["reused"]) == (0, 16)
    assert {r["controller"] for r in record["rows"]} == {"pid", "computed_torque"}
    page = (tmp_path / "build" / "planar2" / "report" / "report.md").read_text()
    section = page[page.index("## Monte Carlo robustness") :]
    assert "8 draws" in section and "engine c" in section and "| computed_torque" in section
    assert not (tmp_path / "terminal_worker" / "runs").exists()
    assert (tmp_path / "build" / "planar2" / "report" / "figures" / "montecarlo_boxes.png").exists()
