"""The report: its numbers are the commands' numbers, and every figure is real."""

from __future__ import annotations

import base64
import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_support import run_modelgen


def _cli(*args, cwd=None):
    proc = run_modelgen(*args, cwd=cwd, timeout=900)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


@pytest.fixture(scope="module")
def report(sprinta_build):
    assert sprinta_build["proc"].returncode == 0, sprinta_build["proc"].stderr
    folder = sprinta_build["out"] / "report"
    return {
        "folder": folder,
        "md": (folder / "report.md").read_text(),
        "html": (folder / "report.html").read_text(),
        "data": json.loads((folder / "report.json").read_text()),
        "out": sprinta_build["out"],
    }


@pytest.mark.parametrize(
    "controller,model,test",
    [
        ("pid", "simplified", "circle"),
        ("controller2", "simplified", "goalpost"),
        ("controller1", "full", "straight_line"),
    ],
)
def test_simulation_numbers_are_what_simulate_prints(report, controller, model, test):
    printed = {}
    for line in _cli(
        "simulate", "sprinta", "--controller", controller, "--trajectory", test, "--model", model
    ).splitlines():
        key, value = line.split(None, 1)
        if key == "ran":  # what ran, stated before the numbers
            assert "plant calibrated" in value and "engine python" in value, value
            continue
        try:
            printed[key] = json.loads(value)
        except json.JSONDecodeError:  # the zone-occupancy lines are for reading, not metrics
            assert controller.startswith("controller"), line
    want_model = "-" if controller == "pid" else model
    row = next(
        r
        for r in report["data"]["simulations"]
        if (r["test"], r["controller"], r["model"]) == (test, controller, want_model)
    )
    for key, value in printed.items():
        assert row["metrics"][key] == value, key
    # and the Markdown table rows show exactly those values (counts as integers, mm to 0.1)
    label = controller + ("" if controller == "pid" else f" ({model})")

    def line_of(caption: str) -> str:
        section = report["md"].split(f"*{test}: {caption}")[1]
        return next(ln for ln in section.splitlines() if ln.startswith(f"| {label} |"))

    cells = lambda values: "| " + " | ".join(f"{x:.0f}" for x in values) + " |"  # noqa: E731
    assert cells(printed["abs_error_max_counts"]) in line_of("|E|max")
    assert f"| {printed['cartesian_deviation_max_mm']:.1f} |" in line_of("|E|max")
    assert cells(printed["abs_error_integral_counts_s"]) in line_of("integral of |E|")
    # the build's per-run file holds the same metrics
    name = f"{test}_{controller}" + ("" if controller == "pid" else f"_{model}")
    assert json.loads((report["out"] / "simulations" / f"{name}.json").read_text()) == row["metrics"]


def test_budget_numbers_are_what_budget_prints(report, tmp_path):
    out = tmp_path / "b.json"
    text = _cli("budget", "sprinta", "--package", str(report["out"] / "c"), "--out", str(out))
    fresh = json.loads(out.read_text())
    in_report = report["data"]["budgets"]
    assert in_report == json.loads((report["out"] / "budgets.json").read_text())
    for a, b in zip(fresh["rows"], in_report["rows"]):
        assert a["name"] == b["name"]
        for key in (
            "arithmetic",
            "transcendental",
            "m4_min",
            "m4_max",
            "m4_mean",
            "m4_cycles",
            "m4_cycles_wait",
            "m4_us",
            "period_share",
            "m4_flash_bytes",
            "host_instructions",
            "verdicts",
        ):
            assert a[key] == b[key], (a["name"], key)
        # the printed table and the report's table show the same M4 count
        assert re.search(rf"^{re.escape(a['name'])}\s+\d+\s+\d+\s+{a['m4_max']}\s", text, re.M), a["name"]
        assert f"| {b['name']} | {b['arithmetic']} | {b['transcendental']} | {b['m4_max']} |" in report["md"]


def test_accuracy_numbers_are_what_accuracy_prints(report):
    printed = json.loads(_cli("accuracy", "sprinta", "--json"))
    assert printed == report["data"]["accuracy"]
    eq96 = next(r for r in printed["rows"] if r["model"] == "eq96" and r["case"] == "circle")
    rms = " | ".join(f"{x:.2f}" for x in eq96["total"]["rms_Nm"])
    assert f"| eq96 | circle | {rms} |" in report["md"]


def test_every_figure_exists_and_is_a_real_picture(report):
    import matplotlib.image as mpimg

    names = re.findall(r"\(figures/([\w.]+\.png)\)", report["md"])
    assert len(names) >= 20 and len(set(names)) == len(names)
    for name in names:
        path = report["folder"] / "figures" / name
        data = path.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", name
        assert len(data) > 10_000, (name, len(data))
        img = mpimg.imread(path)
        rgb = img[..., :3].reshape(-1, 3)
        ink = np.mean(np.any(rgb < 0.9, axis=1))
        assert ink > 0.02, (name, ink)  # not blank
        packed = (rgb * 255).astype(np.int64) @ np.array([65536, 256, 1])  # one integer per colour: a 1-D unique
        assert len(np.unique(packed)) > 50, name  # lines, text, colours
    # what the report promises for each test
    for test in ("straight_line", "goalpost", "circle"):
        for kind in ("motors", "errors", "torques", "phase", "psi", "path"):
            assert f"{test}_{kind}.png" in names
    for name in (
        "accuracy_rms.png",
        "accuracy_terms.png",
        "accuracy_cost.png",
        "accuracy_patterns.png",
        "transmission_law.png",
        "motor_demands.png",
    ):
        assert name in names


def test_no_figure_has_overlapping_labels(report):
    """Every figure of the build's report was checked as it was drawn: no two drawn texts (titles,
    axis, tick and legend labels) overlap (modelgen.report.plots.text_overlaps, recorded in the PNG)."""
    from modelgen.report.plots import png_overlaps

    figures = sorted((report["folder"] / "figures").glob("*.png"))
    assert len(figures) >= 20
    assert {p.name: png_overlaps(p.read_bytes()) for p in figures if png_overlaps(p.read_bytes())} == {}


def test_the_overlap_check_finds_overlaps_and_ignores_undrawn_ticks():
    import matplotlib.pyplot as plt

    from modelgen.report.plots import _png, png_overlaps, text_overlaps

    fig, ax = plt.subplots(figsize=(4, 3))
    ax.plot([0, 1], [0, 1e5])  # the locator's ticks beyond the view keep labels that are not drawn
    ax.set_ylabel("torque (N m)")
    assert text_overlaps(fig) == []
    ax.text(0.5, 5e4, "a label")
    ax.text(0.52, 5e4, "another label")
    found = text_overlaps(fig)
    assert found == ["a label | another label"]
    assert png_overlaps(_png(fig)) == found


def test_html_is_self_contained_with_the_same_figures(report):
    html = report["html"]
    srcs = re.findall(r'<img src="([^"]+)"', html)
    assert len(srcs) == len(re.findall(r"\(figures/[\w.]+\.png\)", report["md"]))
    files = {p.read_bytes() for p in (report["folder"] / "figures").glob("*.png")}
    for src in srcs:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1]) in files
    # self-contained: the one library script and the plot calls are inline, nothing is fetched
    assert not re.search(r"<(script|img|link|iframe)[^>]*\s(src|href)=\"?https?:", html)
    assert not re.search(r"<script[^>]*\ssrc=", html)
    plots = re.findall(r'<div class="plot" id="([\w-]+)"></div>', html)
    assert len(plots) == 3 and html.count("<script>") == 2  # the library, then the plots' data


def test_report_states_its_provenance(report, sprinta):
    prov = report["data"]["provenance"]
    assert prov["description_sha256"] == sprinta.hash
    assert prov["variants"] == sprinta.data.variants.model_dump()
    assert set(prov["dependencies"]) >= {"casadi", "sympy", "numpy", "matplotlib"}
    assert prov["generator"].startswith("modelgen ")
    assert re.match(r"\d{4}-\d\d-\d\d \d\d:\d\d:\d\d UTC", prov["date_utc"])
    assert sprinta.hash[:16] in report["md"] and sprinta.hash[:16] in report["html"]
    for thesis_value in ("| 969 | 2661 | 10053 |", "| 628 | 1949 | 2301 |"):  # tables 2-4 beside the simulation
        assert thesis_value in report["md"]


def test_report_command_for_the_planar_arm_without_budgets(tmp_path):
    out = tmp_path / "r"
    proc = subprocess.run(
        [sys.executable, "-m", "modelgen.cli", "report", "planar2", "--no-budgets", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads((out / "report.json").read_text())
    assert data["budgets"] is None
    assert {r["controller"] for r in data["simulations"]} == {
        "vsc_fixed",
        "vsc_indexed",
        "vsc_integral",
        "slotine_boundary",
    }
    md = (out / "report.md").read_text()
    assert "Not measured: left out (--no-budgets)" in md
    # no measured robot: no column of the thesis's robot (issue 22: a column full of "-")
    assert "the thesis's robot" not in md
    figures = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert "chapter5_phase.png" in figures and "transmission_law.png" not in figures  # no gimbal drives
    assert all((out / "figures" / f).stat().st_size > 10_000 for f in figures)
    from modelgen.report.plots import png_overlaps

    assert {f: png_overlaps((out / "figures" / f).read_bytes()) for f in figures} == {f: [] for f in figures}
    # the chapter-5 finding the report shows: fixed bounds chatter far more than indexed ones
    chat = {r["controller"]: max(r["metrics"]["chattering_Nm_per_s"]) for r in data["simulations"]}
    assert chat["vsc_fixed"] > 15 * chat["vsc_indexed"]


def test_primary_comparison_runs_every_law_at_one_shared_bandwidth(report, sprinta_study):
    """Issue 23: the report's primary tables are the equal-footing comparison (every law at the study
    file's experiment bandwidth by its own tuning rule); the prediction is also shown at each law's own
    gains, and the report says which orderings change between the two."""
    data = report["data"]
    w = sprinta_study.study_plan.experiment.bandwidth
    assert w is not None
    rows = data["simulations"]
    assert rows and {r["footing"] for r in rows} == {"shared"}
    assert {r["metrics"]["provenance"]["bandwidth_rad_s"] for r in rows} == {round(w, 4)}
    pred = data["prediction"]
    assert pred["primary"] == "shared" and set(pred["footings"]) == {"shared", "own"}
    own_w = pred["footings"]["own"]["bandwidth_rad_s"]
    from modelgen.control import spec

    data_file_w = spec("controller1").tuning.bandwidth(sprinta_study.default_gains.table("controller1"))
    assert own_w["controller1 (simplified)"] == pytest.approx(data_file_w, abs=1e-4) and abs(data_file_w - w) > 1
    # the other footing's runs are what `simulate --footing own` prints
    other = next(
        r
        for r in data["simulations_other_footing"]
        if (r["test"], r["controller"], r["model"]) == ("circle", "controller1", "simplified")
    )
    printed = {}
    for line in _cli(
        "simulate", "sprinta", "--controller", "controller1", "--trajectory", "circle", "--footing", "own"
    ).splitlines():
        key, value = line.split(None, 1)
        if key in ("abs_error_max_counts", "abs_error_integral_counts_s"):
            printed[key] = json.loads(value)
    assert printed and all(other["metrics"][k] == v for k, v in printed.items())
    # the primary table's header names its footing, and the report answers whether the ordering depends on it
    changed = pred["changed_with_footing"]
    assert "every law at one shared bandwidth (shared footing" in report["md"]
    verdict = "Does the ordering depend on the footing?"
    assert verdict in report["md"]
    if changed:
        assert f"Yes: {len(changed)} of the {pred['footings']['shared']['compared']}" in report["md"]
    else:
        assert "No: every simulated ordering" in report["md"]


def test_no_user_text_becomes_html_in_either_page():
    """Issue 24: a hostile robot title, section text, table cell, caption and description path reach
    the HTML escaped and the Markdown with every tag-opening '<' neutralised."""
    from modelgen.report.document import Interactive, Report, Section, Table

    evil = "<img src=x onerror=alert(7)>"
    prov = {
        "date_utc": "now",
        "generator": "modelgen",
        "description": f"/tmp/{evil}/arm.toml",
        "description_sha256": "0" * 64,
    }
    report = Report(
        f"modelgen report: {evil}",
        [
            Section(
                f"title {evil}",
                text=[f"text {evil} and `code {evil}` and a < b"],
                tables=[Table([evil], [[evil]], evil)],
                interactive=[
                    Interactive(f'x"{evil}', evil, {"data": [{"name": f"</script>{evil}<!--"}], "layout": {}})
                ],
            )
        ],
        {"provenance": prov},
        cites_thesis=False,
    )
    files = report.files()
    html, md = files["report.html"].decode(), files["report.md"].decode()
    assert "<img" not in html and "onerror=alert(7)&gt;" in html and "&lt;img" in html
    # a plot's data and id stay inside its script: no "</script>" or "<!--" of the user's, no quote
    assert html.count("</script>") == 2 and html.split("<body>", 1)[1].count("<!--") == 1  # the template's
    assert 'id="plot-x__img_src_x_onerror_alert_7__"' in html
    assert "<img" not in md and md.count("&lt;img") >= 6
    assert "a < b" in md  # a comparison stays readable


CHROMIUM_FLAGS = [  # this machine's closed network refuses Chromium's background connections
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def test_report_in_a_real_browser(report, tmp_path):
    """The HTML report in headless Chromium (Debian's, driven by Playwright: no browser download):
    no console error, every figure decoded, the summary's checks visible without scrolling at
    1400 x 900, and in print layout on an A4 page no table wider than the page. The screenshot is
    kept (MODELGEN_TEST_ARTIFACTS, else the test's temporary folder)."""
    import importlib.util
    import os
    import shutil

    from codegen_support import need

    chromium = shutil.which(need("chromium"))
    assert chromium is not None
    if importlib.util.find_spec("playwright") is None:
        if os.environ.get("CI"):
            pytest.fail("playwright is not installed: the test extra must install it")
        pytest.skip("playwright is not installed (pip install -e '.[test]')")
    from playwright.sync_api import sync_playwright

    artefacts = Path(os.environ.get("MODELGEN_TEST_ARTIFACTS", tmp_path))
    artefacts.mkdir(parents=True, exist_ok=True)
    url = (report["folder"] / "report.html").resolve().as_uri()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_FLAGS, timeout=120_000)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            errors: list[str] = []
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(url, wait_until="load")
            images = page.evaluate(
                "() => Array.from(document.images).map(i => [i.alt, i.complete && i.naturalWidth > 0])"
            )
            assert len(images) >= 20 and all(ok for _, ok in images), [a for a, ok in images if not ok]
            # every interactive figure drawn by the embedded Plotly: its panels and one trace per run and motor
            plots = page.evaluate(
                """() => Array.from(document.querySelectorAll('div.plot')).map(d => [d.id,
                       d.querySelectorAll('svg.main-svg').length, d.querySelectorAll('.scatterlayer .trace').length])"""
            )
            assert len(plots) == 3 and all(svgs > 0 and traces == 9 for _, svgs, traces in plots), plots
            summary = page.evaluate(
                """() => { const h = Array.from(document.querySelectorAll('h2')).find(e => e.textContent === 'Summary');
                           const p = h.nextElementSibling; return [h.getBoundingClientRect().top,
                           p.textContent, p.getBoundingClientRect().bottom]; }"""
            )
            assert summary[1].startswith("Checks.") and summary[2] < 900, summary
            page.screenshot(path=str(artefacts / "report.png"))
            print(f"screenshot: {artefacts / 'report.png'}")
            # A4 portrait, 15 mm margins: 180 mm of 96 dpi CSS pixels
            page.set_viewport_size({"width": 680, "height": 1000})
            page.emulate_media(media="print")
            too_wide = page.evaluate(
                """() => Array.from(document.querySelectorAll('table')).filter(
                       t => t.getBoundingClientRect().right > document.documentElement.clientWidth + 1
                   ).map(t => t.rows[0].textContent.slice(0, 60))"""
            )
            assert too_wide == []
            assert errors == []
        finally:
            browser.close()
