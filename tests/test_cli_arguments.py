"""Issue 24: a bad batch argument is one line and exit 2 — a worker count beyond the stated bound, a
scheduler that does not answer within the stated timeout, an address that is not one — and nothing is
started or written."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest

from modelgen.analysis.batch import SCHEDULER_TIMEOUT_S


@pytest.mark.parametrize(
    "args, words",
    [
        (["--workers", "1000"], ["--workers", "0<=x<=256"]),
        (["--workers", "-1"], ["--workers", "0<=x<=256"]),
        (["--scheduler", "tcp://127.0.0.1:9"], ["--scheduler tcp://127.0.0.1:9", f"within {SCHEDULER_TIMEOUT_S} s"]),
        (["--scheduler", "garbage::://x"], ["--scheduler garbage::://x", "unknown address scheme"]),
    ],
    ids=["too-many-workers", "negative-workers", "closed-port", "garbage-address"],
)
def test_a_bad_batch_argument_is_one_line(args, words, tmp_path):
    out = tmp_path / "mc.json"
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "modelgen", "montecarlo", "sprinta", "--runs", "2", "--out", str(out), *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    took = time.perf_counter() - t0
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    # the stated timeout, with room for the interpreter's start and the study's checks
    assert took < SCHEDULER_TIMEOUT_S + 30, took
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_study_defaults_come_from_the_robots_data(tmp_path):
    """Issue 26: sensitivity's default law is the study file's last zone law, not a SPRINTA name: on
    planar2 (no zone law compared) it is a one-line error saying so; a law that is no zone law names
    the registry's zone laws; the vibration study of a robot without a [vibration] table says so, and
    the uncertainty of one without a [calibration] table."""
    runs = [
        (["sensitivity", "planar2"], "no zone law among the comparison runs: give --controller"),
        (["sensitivity", "planar2", "--controller", "pid"], "--controller pid: not a zone controller (controller1"),
        (["vibration", "planar2"], "no [vibration] table"),
        (["uncertainty", "planar2"], "no [calibration] table"),
    ]
    for args, words in runs:
        proc = subprocess.run(
            [sys.executable, "-m", "modelgen", *args], capture_output=True, text=True, timeout=120, cwd=tmp_path
        )
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode != 0 and len(lines) == 1 and words in lines[0], (args, proc.stderr)
    assert list(tmp_path.iterdir()) == []


def test_a_reader_that_goes_away_ends_the_command_quietly(tmp_path):
    """`modelgen generate planar2 | head -0`: stdout's reader is gone before the summary line; the
    command stops with the shell's SIGPIPE status and no "internal error", its files in place."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "modelgen.cli", "generate", "planar2", "--out", str(tmp_path / "p")],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # before the child's first write: it takes a second to import
    err = proc.stderr.read()
    assert proc.wait(timeout=300) == 141, err
    assert "error" not in err, err
    assert (tmp_path / "p" / "planar2.h").is_file()
