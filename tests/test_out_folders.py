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


def test_modelgen_replaces_what_it_wrote_and_nothing_edited_or_added(tmp_path):
    """Issue 24: a folder is modelgen's only while it holds what its marker lists (each file's
    SHA-256) and what the package's own build makes: an edited or an added file stops the
    replacement, naming the file; a removed one does not."""
    out = tmp_path / "pkg"
    assert _generate(out).exit_code == 0
    assert (out / MARKER).is_file() and written_by_modelgen(out)
    listed = json.loads((out / MARKER).read_text())["files"]
    present = [p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file() and p.name != MARKER]
    assert sorted(listed) == sorted(present)
    (out / "planar2.c").write_text("my fix")
    _one_line_error(_generate(out), str(out), "planar2.c was changed since modelgen wrote it")
    assert (out / "planar2.c").read_text() == "my fix"
    (out / "planar2.c").unlink()
    (out / "planar2.o").write_bytes(b"\x7fELF")  # what its Makefile and a CMake build inside it make
    (out / "build").mkdir()
    (out / "build" / "CMakeCache.txt").write_text("x")
    assert _generate(out).exit_code == 0
    assert (out / "planar2.c").read_text() != "my fix"
    assert not (out / "planar2.o").exists() and not (out / "build").exists()
    (out / "mine.txt").write_text("my notes")
    _one_line_error(_generate(out), str(out), "mine.txt was not written by modelgen")
    assert (out / "mine.txt").read_text() == "my notes"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pkg"]


def test_a_marker_copied_from_elsewhere_does_not_make_a_folder_modelgens(tmp_path):
    out = tmp_path / "pkg"
    assert _generate(out).exit_code == 0
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / MARKER).write_bytes((out / MARKER).read_bytes())
    (mine / "planar2.c").write_text("mine, of a listed name")
    (mine / "notes.txt").write_text("mine")
    _one_line_error(_generate(mine), str(mine), "was not written by modelgen")  # notes.txt, planar2.c changed
    assert (mine / "notes.txt").read_text() == "mine" and (mine / "planar2.c").read_text() == "mine, of a listed name"
    (mine / "notes.txt").unlink()
    _one_line_error(_generate(mine), str(mine), "planar2.c was changed since modelgen wrote it")


def test_a_folder_modelgen_wrote_inside_another_is_judged_by_its_own_marker(tmp_path):
    """`modelgen report` into a build's report/ (listed in the build's marker), then the build again:
    both are replaced; a user's file in the inner folder stops both."""
    from modelgen.fileio import foreign_content, write_tree_atomically

    outer = tmp_path / "build"
    write_tree_atomically({"summary.json": b"{}", "report/report.md": b"old"}, outer)
    assert foreign_content(outer / "report") is None  # by the build's marker
    write_tree_atomically({"report.md": b"new", "report.html": b"<p>"}, outer / "report")
    assert foreign_content(outer) is None and foreign_content(outer / "report") is None
    (outer / "report" / "mine.txt").write_text("x")
    assert foreign_content(outer) == "report/: mine.txt was not written by modelgen"
    (outer / "report" / "mine.txt").unlink()
    write_tree_atomically({"summary.json": b"{}", "report/report.md": b"again"}, outer)
    (outer / "report" / "mine.txt").write_text("x")
    assert foreign_content(outer / "report").startswith("mine.txt was not written by modelgen (listed in ")


def test_stored_study_records_are_carried_over_a_rebuild(tmp_path):
    from modelgen.fileio import foreign_content, write_file_atomically, write_tree_atomically

    out = tmp_path / "build"
    write_tree_atomically({"summary.json": b"1"}, out, keep=("studies",))
    write_file_atomically('{"kind": "montecarlo"}', out / "studies" / "montecarlo.json")
    assert foreign_content(out) is None
    write_tree_atomically({"summary.json": b"2"}, out, keep=("studies",))
    assert (out / "summary.json").read_bytes() == b"2"
    assert (out / "studies" / "montecarlo.json").read_text() == '{"kind": "montecarlo"}'


def test_json_fields_naming_modelgen_do_not_make_a_folder_modelgens(tmp_path):
    """Issue 24: a user's folder whose summary.json says "generator": "modelgen" was replaced; only
    modelgen's marker counts (and the fixed marker text of releases before the listing)."""
    build = tmp_path / "build"
    build.mkdir()
    (build / "summary.json").write_text(json.dumps({"generator": "modelgen 0.1.0", "passed": True}))
    report = tmp_path / "report"
    report.mkdir()
    (report / "report.json").write_text(json.dumps({"provenance": {"generator": "modelgen 0.1.0"}}))
    legacy = tmp_path / "legacy"
    legacy.mkdir()
    (legacy / "summary.json").write_text("{}")
    (legacy / MARKER).write_bytes(
        b"This folder was written by modelgen, which may replace it whole; nothing else in it is kept.\n"
    )
    assert not written_by_modelgen(build) and not written_by_modelgen(report) and written_by_modelgen(legacy)


def test_a_single_output_file_is_replaced_only_while_it_is_what_modelgen_wrote(tmp_path, monkeypatch):
    """--out FILE follows the folders' rule: replaced only if modelgen wrote it and nobody changed it
    (its sidecar records the content); a symbolic link is followed; the temporary file has a fresh
    exclusive name, so a link planted at a predictable one is never written through."""
    monkeypatch.chdir(tmp_path)
    run = lambda: CliRunner().invoke(main, ["trajectory", "planar2", "chapter5", "--out", "t.csv"])  # noqa: E731
    assert run().exit_code == 0
    first = (tmp_path / "t.csv").read_bytes()
    assert run().exit_code == 0 and (tmp_path / "t.csv").read_bytes() == first
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    (tmp_path / ".t.csv.tmp").symlink_to(victim)  # the name the writer used before
    (tmp_path / "t.csv").write_text("edited by me")
    _one_line_error(run(), "t.csv", "modelgen did not write it")
    assert (tmp_path / "t.csv").read_text() == "edited by me" and victim.read_text() == "keep"
    (tmp_path / "t.csv").unlink()
    (tmp_path / "mine.csv").write_text("mine")
    (tmp_path / "t.csv").symlink_to(tmp_path / "mine.csv")
    _one_line_error(run(), "t.csv", "modelgen did not write it")
    (tmp_path / "t.csv").unlink()
    (tmp_path / "real.csv").unlink(missing_ok=True)
    (tmp_path / "link.csv").symlink_to(tmp_path / "real.csv")
    assert CliRunner().invoke(main, ["trajectory", "planar2", "chapter5", "--out", "link.csv"]).exit_code == 0
    assert (tmp_path / "link.csv").is_symlink() and (tmp_path / "real.csv").read_bytes() == first
    (tmp_path / ".t.csv.tmp").unlink()
    assert victim.read_text() == "keep" and not list(tmp_path.glob("*.tmp")) and not list(tmp_path.glob(".*.tmp"))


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


def test_a_single_file_written_into_a_folder_modelgen_wrote_is_recorded_in_its_marker(tmp_path):
    """`modelgen budget` writes build/ROBOT/budgets.json into the build's folder: the build's marker
    records the new content (no sidecar), so the next build still replaces the folder; a user's edit
    of that file stops both."""
    from modelgen.fileio import foreign_content, write_file_atomically, write_tree_atomically

    out = tmp_path / "build"
    write_tree_atomically({"summary.json": b"{}", "budgets.json": b"old"}, out)
    write_file_atomically("new", out / "budgets.json")
    write_file_atomically("added", out / "extra.json")
    assert foreign_content(out) is None and not list(out.glob(".*.modelgen"))
    listed = json.loads((out / MARKER).read_text())["files"]
    assert set(listed) == {"summary.json", "budgets.json", "extra.json"}
    (out / "budgets.json").write_text("mine")
    assert foreign_content(out) == "budgets.json was changed since modelgen wrote it"
    with pytest.raises(Exception, match="modelgen did not write it"):
        write_file_atomically("again", out / "budgets.json")
    assert (out / "budgets.json").read_text() == "mine"


def test_a_relative_out_folder_is_replaced_too(tmp_path, monkeypatch):
    """`modelgen build sprinta` twice writes build/sprinta, a relative folder, twice."""
    monkeypatch.chdir(tmp_path)
    assert _generate("pkg").exit_code == 0
    result = _generate("pkg")
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pkg"]


def test_study_records_written_before_the_first_build_do_not_block_it(tmp_path):
    """A study command run before any build writes build/ROBOT/studies/KIND.json (with its sidecar)
    into a folder with no marker: the build takes the folder and carries the records over; a user's
    file beside them, or a record edited since, still blocks it."""
    from modelgen.fileio import foreign_content, write_file_atomically, write_tree_atomically

    out = tmp_path / "build"
    write_file_atomically('{"kind": "fairtune"}', out / "studies" / "fairtune.json")
    assert foreign_content(out) is not None  # without the carried-over folder named: no marker
    assert foreign_content(out, ("studies",)) is None
    (out / "mine.txt").write_text("x")
    assert "has no .modelgen-output marker" in foreign_content(out, ("studies",))
    (out / "mine.txt").unlink()
    (out / "studies" / "fairtune.json").write_text('{"kind": "edited"}')
    assert "marker" in foreign_content(out, ("studies",))
    (out / "studies" / "fairtune.json").write_text('{"kind": "fairtune"}')
    write_tree_atomically({"summary.json": b"1"}, out, keep=("studies",))
    assert (out / "studies" / "fairtune.json").read_text() == '{"kind": "fairtune"}'
    assert foreign_content(out) is None and (out / "summary.json").read_bytes() == b"1"
