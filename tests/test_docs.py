"""The documentation: the MkDocs site builds in strict mode (a broken link, an anchor that does not
exist, a page left out of the navigation or a reference mkdocstrings cannot resolve fails), its
command-line reference names every command and option of the click commands, and the README stays
the short front door (issue 26)."""

from __future__ import annotations

import html
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import click
import pytest

from modelgen.cli import main as cli

ROOT = Path(__file__).resolve().parents[1]


def _commands() -> dict[str, click.Command]:
    ctx = click.Context(cli)
    return {name: cli.get_command(ctx, name) for name in cli.list_commands(ctx)}


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    if importlib.util.find_spec("mkdocs") is None:
        if os.environ.get("CI"):
            pytest.fail("mkdocs is not installed: the test extra must install it")
        pytest.skip("mkdocs is not installed (pip install -e '.[docs]')")
    out = tmp_path_factory.mktemp("site")
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return out


def _text(page: Path) -> str:
    return html.unescape(re.sub(r"<[^>]+>", " ", page.read_text()))


def test_site_builds_strict_with_every_page(site):
    for page in ("index", "getting-started", "reference/cli", "reference/api", "formats/description"):
        assert (site / page / "index.html").is_file() if page != "index" else (site / "index.html").is_file()
    docs = {p.relative_to(ROOT / "docs").with_suffix("").as_posix() for p in (ROOT / "docs").rglob("*.md")}
    built = {p.relative_to(site).parent.as_posix() for p in site.rglob("index.html")}
    missing = {d for d in docs if d != "index" and d not in built}
    assert not missing, missing


def test_cli_reference_names_every_command_and_option(site):
    text = _text(site / "reference" / "cli" / "index.html")
    absent = []
    for name, command in _commands().items():
        if f"modelgen {name}" not in text:
            absent.append(name)
        for param in command.params:
            for opt in getattr(param, "opts", []):
                if opt.startswith("-") and opt not in text:
                    absent.append(f"{name} {opt}")
    assert not absent, absent
    assert "%%" not in text  # a help text with an escaped percent printed literally


def test_api_reference_documents_every_public_function(site):
    from modelgen import api

    text = _text(site / "reference" / "api" / "index.html")
    public = [n for n, v in vars(api).items() if callable(v) and not n.startswith("_") and v.__module__ == api.__name__]
    assert public
    assert not [n for n in public if n not in text]


@pytest.mark.parametrize("robot", ["sprinta", "planar2"])
def test_c_api_page_is_the_committed_manifest(robot, site):
    """The page is what scripts/update-formats writes from the committed package's manifest, and
    the built site names every function (both precisions) and controller of it."""
    import json

    from modelgen.codegen.api_reference import c_api_markdown

    manifest = json.loads((ROOT / "generated" / robot / "manifest.json").read_text())
    page = ROOT / "docs" / "reference" / f"c-api-{robot}.md"
    assert page.read_text() == c_api_markdown(manifest, f"generated/{robot}"), "run scripts/update-formats"
    text = _text(site / "reference" / f"c-api-{robot}" / "index.html")
    names = [f["name"] for f in manifest["functions"]] + [f["name"] + "_f32" for f in manifest["functions"]]
    names += [c["name"] for c in manifest.get("controllers", [])]
    assert names and not [n for n in names if n not in text]
    for f in manifest["functions"]:
        assert all(sig in text for sig in f["signatures"].values()), f["name"]


def test_readme_is_the_short_front_door():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150
    # its two commands first, as the brief has them
    block = readme[readme.index("```sh\n") + 6 :]
    first, second = block.splitlines()[:2]
    assert "modelgen build sprinta" in first and "pytest" in second
    for target in re.findall(r"\]\(((?:docs|generated)/[^)#]+)", readme):
        assert (ROOT / target).exists(), target


def test_getting_started_names_every_command():
    text = (ROOT / "docs" / "getting-started.md").read_text()
    assert not [n for n in _commands() if f"`{n}`" not in text]
