"""`--out` never destroys what modelgen did not write: a user's folder, a folder of other packages, a
symbolic link, an unwritable or over-long path; only the siblings modelgen's own swap journal names are removed."""

from __future__ import annotations

import json
import os
import time

import pytest
from click.testing import CliRunner

from modelgen.cli import main
from modelgen.fileio import MARKER, written_by_modelgen


def _generate(out) -> object:
    return CliRunner().invoke(main, ["generate", "planar2", "--out", str(out)])


def _one_line_error(result, *words):
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.output, lines
    for w in words:
        assert w in lines[0], (w, lines[0])


def test_a_folder_with_a_users_file_is_refused_and_kept(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("my notes")
    _one_line_error(_generate(out), str(out), "did not write")
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
    assert (out / "notes.txt").read_text() == "my notes"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]


def test_a_folder_holding_other_packages_is_refused(tmp_path):
    parent = tmp_path / "generated"
    assert _generate(parent / "planar2").exit_code == 0
    assert _generate(parent / "other").exit_code == 0
    before = {p.relative_to(parent): p.read_bytes() for p in parent.rglob("*") if p.is_file()}
    _one_line_error(_generate(parent), str(parent))
    after = {p.relative_to(parent): p.read_bytes() for p in parent.rglob("*") if p.is_file()}
    assert after == before


def test_modelgen_replaces_what_it_wrote(tmp_path):
    out = tmp_path / "pkg"
    assert _generate(out).exit_code == 0
    assert (out / MARKER).is_file() and written_by_modelgen(out)
    (out / "planar2.c").write_text("stale")
    assert _generate(out).exit_code == 0
    assert (out / "planar2.c").read_text() != "stale"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pkg"]


def test_a_symbolic_link_is_followed_not_replaced(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    link = tmp_path / "link"
    link.symlink_to(real, target_is_directory=True)
    assert _generate(link).exit_code == 0
    assert link.is_symlink() and (real / "planar2.h").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "real"]
    # a link to a user's folder is refused like the folder itself
    (tmp_path / "users").mkdir()
    (tmp_path / "users" / "keep.txt").write_text("x")
    link2 = tmp_path / "link2"
    link2.symlink_to(tmp_path / "users", target_is_directory=True)
    _one_line_error(_generate(link2), "did not write")
    assert sorted(p.name for p in (tmp_path / "users").iterdir()) == ["keep.txt"]


def test_an_unwritable_place_is_one_line(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    _one_line_error(_generate(blocker / "pkg"), str(blocker / "pkg"))
    assert blocker.read_text() == "not a folder"
    if os.geteuid() != 0:  # root writes through permission bits
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        try:
            _one_line_error(_generate(ro / "pkg"), str(ro / "pkg"))
            assert list(ro.iterdir()) == []
        finally:
            ro.chmod(0o755)


def test_an_over_long_path_is_one_line(tmp_path):
    out = tmp_path / ("x" * 300)
    _one_line_error(_generate(out), "x" * 20)
    assert list(tmp_path.iterdir()) == []


def test_a_build_into_a_users_folder_is_refused_before_any_work(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.pdf").write_bytes(b"%PDF")
    t0 = time.perf_counter()
    result = CliRunner().invoke(main, ["build", "planar2", "--out", str(out)])
    _one_line_error(result, str(out), "did not write")
    assert time.perf_counter() - t0 < 10, "refused only after doing the work"
    assert sorted(p.name for p in out.iterdir()) == ["thesis.pdf"]


def test_only_the_siblings_a_journal_names_are_removed(tmp_path):
    """Issue 24: modelgen removes what it can prove it wrote: the siblings its own swap journal names
    (a killed run's), never a folder because of its name or age (a user's `.pkg.modelgen-old-12345`
    backup or `.pkg.backup` stays)."""
    from modelgen.fileio import write_tree_atomically

    target = tmp_path / "pkg"
    assert _generate(target).exit_code == 0
    users = [tmp_path / ".pkg.modelgen-old-12345", tmp_path / ".pkg.backup"]
    killed = tmp_path / ".pkg.modelgen-new-abcd"
    for d in (*users, killed):
        d.mkdir()
        (d / "f").write_text("x")
        old = time.time() - 7 * 86400
        os.utime(d, (old, old))
    (tmp_path / ".pkg.modelgen-swap").write_text(json.dumps({"new": killed.name, "old": killed.name}))
    write_tree_atomically({"a.txt": b"x"}, target)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([u.name for u in users] + ["pkg"])


@pytest.mark.parametrize("command", [["trajectory", "planar2", "chapter5"], ["accuracy", "planar2"]])
def test_read_only_commands_write_nothing(tmp_path, command, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = CliRunner().invoke(main, command)
    assert result.exit_code == 0, result.output
    assert list(tmp_path.iterdir()) == []


def test_a_build_or_report_of_an_earlier_modelgen_is_recognised(tmp_path):
    """Folders written before the marker existed name modelgen in their summary or report."""
    import json

    build = tmp_path / "build"
    build.mkdir()
    (build / "summary.json").write_text(json.dumps({"generator": "modelgen 0.1.0", "passed": True}))
    report = tmp_path / "report"
    report.mkdir()
    (report / "report.json").write_text(json.dumps({"provenance": {"generator": "modelgen 0.1.0"}}))
    other = tmp_path / "other"
    other.mkdir()
    (other / "summary.json").write_text(json.dumps({"generator": "someone else"}))
    assert written_by_modelgen(build) and written_by_modelgen(report) and not written_by_modelgen(other)
