"""Issue 24: replacing an output folder cannot lose it. The swap is killed (as SIGKILL would: no
cleanup) or interrupted (SIGINT's KeyboardInterrupt) at each of its steps. Interrupted, the folder
holds the old content or the new one, whole, and nothing else is left; killed, the next run's
recovery (from the journal written before the first rename) puts the old or the new content back,
and removes every sibling and the journal."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from modelgen.fileio import MARKER, write_tree_atomically

WRITE = (
    "import sys; from pathlib import Path; from modelgen.fileio import write_tree_atomically; "
    "write_tree_atomically({'a.txt': sys.argv[2].encode(), 'sub/b.txt': sys.argv[2].encode()}, Path(sys.argv[1]))"
)


def _content(folder: Path) -> str | None:
    a, b = folder / "a.txt", folder / "sub" / "b.txt"
    if not (a.is_file() and b.is_file() and (folder / MARKER).is_file()):
        return None
    assert a.read_text() == b.read_text(), "a folder is never half old, half new"
    return a.read_text()


@pytest.mark.parametrize("mode", ["kill", "interrupt"])
@pytest.mark.parametrize("step", ["journal", "renamed_old", "renamed_new"])
def test_a_swap_stopped_at_any_step_keeps_the_old_or_the_new_folder(tmp_path, step, mode):
    out = tmp_path / "pkg"
    write_tree_atomically({"a.txt": b"old", "sub/b.txt": b"old"}, out)
    env = {**os.environ, "MODELGEN_FAULT": f"swap:{step}:{mode}"}
    proc = subprocess.run([sys.executable, "-c", WRITE, str(out), "new"], env=env, capture_output=True, text=True)
    assert proc.returncode != 0  # it was stopped
    if mode == "kill":  # killed between the renames the folder may be absent: the next run recovers it first
        from modelgen.fileio import recover_swap

        recover_swap(out)
        assert sorted(p.name for p in tmp_path.iterdir()) == ["pkg"]
    after = _content(out)
    assert after in ("old", "new"), (step, mode, sorted(p.name for p in tmp_path.iterdir()))
    if mode == "interrupt":  # cleaned up on the way out, and the old folder back where the swap had not ended
        assert after == ("new" if step == "renamed_new" else "old")
        assert sorted(p.name for p in tmp_path.iterdir()) == ["pkg"]
    # the next run finishes the job and leaves only the folder
    write_tree_atomically({"a.txt": b"next", "sub/b.txt": b"next"}, out)
    assert _content(out) == "next"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pkg"]


def test_a_killed_first_write_is_completed_or_absent(tmp_path):
    """No old folder: killed between the journal and the one rename, the next run puts the complete
    new folder in place before writing its own."""
    out = tmp_path / "fresh"
    env = {**os.environ, "MODELGEN_FAULT": "swap:journal:kill"}
    subprocess.run([sys.executable, "-c", WRITE, str(out), "first"], env=env, capture_output=True)
    assert not out.exists()
    from modelgen.fileio import recover_swap

    recover_swap(out)
    assert _content(out) == "first" and sorted(p.name for p in tmp_path.iterdir()) == ["fresh"]


@pytest.mark.parametrize("step", ["journal", "renamed_new"])
def test_ctrl_c_during_a_command_is_one_line_and_the_exit_of_sigint(tmp_path, step):
    """Issue 24: Ctrl-C while `generate` swaps its folder printed click's "Aborted!" and exited 1
    although the package had been installed. Now: one line, exit 130, and the folder is the old
    package (interrupted before the swap) or the new one (after it), whole."""
    out = tmp_path / "pkg"
    cmd = [sys.executable, "-m", "modelgen", "generate", "planar2", "--out", str(out)]
    assert subprocess.run(cmd, capture_output=True).returncode == 0
    manifest = (out / "manifest.json").read_bytes()
    (out / "manifest.json").unlink()  # so the old folder is told apart from a new one
    env = {**os.environ, "MODELGEN_FAULT": f"swap:{step}:interrupt"}
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 130, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines[-1].startswith("modelgen: interrupted;") and "Aborted" not in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and len([x for x in lines if x.startswith("modelgen:")]) == 1
    assert (out / "manifest.json").exists() == (step == "renamed_new")
    if step == "renamed_new":
        assert (out / "manifest.json").read_bytes() == manifest
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pkg"]
