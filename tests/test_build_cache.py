"""Issue 25: a second `modelgen build` of identical inputs reuses the first's files and says so; the
key names everything the files depend on, so any change to an input, the output folder or the code
builds again; --no-cache always runs every stage."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

from modelgen.description import load_robot
from modelgen.pipeline import build_key, load_inputs

FLATARM = Path(__file__).parent / "robots" / "flatarm.toml"


def _build(cwd: Path, *extra: str) -> subprocess.CompletedProcess:
    proc = subprocess.run(
        [sys.executable, "-m", "modelgen.cli", "build", "flatarm.toml", "--out", "out", "--no-budgets", *extra],
        capture_output=True,
        text=True,
        timeout=900,
        cwd=cwd,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def _files(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_a_second_build_of_identical_inputs_is_reused_and_says_so(tmp_path, monkeypatch):
    monkeypatch.setenv("MODELGEN_CACHE", str(tmp_path / "cache"))
    shutil.copy(FLATARM, tmp_path / "flatarm.toml")
    first = _build(tmp_path)
    assert "reusing the build" not in first.stdout
    # issue 26: in a log (stderr not a terminal) each stage is one line at its start and one at its end
    lines = first.stderr.splitlines()
    starts = [x[len("start ") :] for x in lines if x.startswith("start ")]
    ends = [x[len("done  ") :].rsplit(" in ", 1)[0] for x in lines if x.startswith("done  ")]
    assert starts and len(starts) == len(ends) and all(e.startswith(b) for b, e in zip(starts, ends)), lines
    assert "derive the symbolic model" in starts and all(x.endswith(" s") for x in lines if x.startswith("done  "))
    written = _files(tmp_path / "out")
    t0 = time.perf_counter()
    second = _build(tmp_path)
    assert "reusing the build of identical inputs" in second.stdout and "reused (computed in" in second.stdout
    assert _files(tmp_path / "out") == written  # the same files, byte for byte
    print(f"warm build of flatarm: {time.perf_counter() - t0:.1f} s (process start included)")
    forced = _build(tmp_path, "--no-cache")
    assert "reusing the build" not in forced.stdout


def test_the_build_key_changes_with_every_input(tmp_path):
    shutil.copy(FLATARM, tmp_path / "flatarm.toml")
    robot = load_robot(str(tmp_path / "flatarm.toml"))
    key = build_key(load_inputs(robot), tmp_path / "out", budgets=True)
    assert build_key(load_inputs(robot), tmp_path / "out", budgets=True) == key
    assert build_key(load_inputs(robot), tmp_path / "other", budgets=True) != key
    assert build_key(load_inputs(robot), tmp_path / "out", budgets=False) != key
    (tmp_path / "flatarm.toml").write_text((tmp_path / "flatarm.toml").read_text() + "\n# a comment\n")
    changed = load_robot(str(tmp_path / "flatarm.toml"))
    assert build_key(load_inputs(changed), tmp_path / "out", budgets=True)["description"] != key["description"]
    # a data file beside it, written after the first key
    (tmp_path / "flatarm.plant.toml").write_text("# a plant file that does not parse is still an input\n")
    assert build_key(load_inputs(changed), tmp_path / "out", budgets=True)["data_files"]["plant"] is not None
