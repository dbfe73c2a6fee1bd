"""The report a reader opens: `modelgen report ROBOT` wall time, the HTML page's size, and how long
headless Chromium takes to show it (first contentful paint, the load event, every Plotly figure
drawn), measured in one run.

Usage: python benchmarks/report.py [ROBOT]     (default: sprinta; needs Debian's chromium and the
Python playwright package: scripts/install-tools --with-browser, pip install -e '.[test]')
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CHROMIUM_FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update"]


def first_render(html: Path) -> dict[str, float]:
    """Milliseconds from navigation to the first contentful paint, to the load event, and to the
    last Plotly figure drawn (best of three loads)."""
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium")
    assert chromium, "chromium not installed (scripts/install-tools --with-browser)"
    best: dict[str, float] = {}
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_FLAGS)
        for _ in range(3):
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            t0 = time.perf_counter()
            page.goto(html.as_uri(), wait_until="load")
            page.wait_for_function(
                "() => Array.from(document.querySelectorAll('div.plot')).every(d => d.querySelector('svg.main-svg'))"
            )
            drawn = (time.perf_counter() - t0) * 1e3
            timing = page.evaluate(
                """() => { const n = performance.getEntriesByType('navigation')[0];
                           const p = performance.getEntriesByName('first-contentful-paint')[0];
                           return [p ? p.startTime : null, n.loadEventEnd]; }"""
            )
            page.close()
            for key, value in zip(("first_contentful_paint_ms", "load_ms", "plots_drawn_ms"), [*timing, drawn]):
                if value is not None:
                    best[key] = min(best.get(key, float("inf")), float(value))
        browser.close()
    return best


def measure(robot: str = "sprinta") -> dict[str, float]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "report"
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "modelgen.cli", "report", robot, "--out", str(out)], check=True, capture_output=True
        )
        wall = time.perf_counter() - t0
        html = out / "report.html"
        return {
            "report_s": wall,
            "html_mb": html.stat().st_size / 1e6,
            "figures": float(len(list((out / "figures").glob("*.png")))),
            **first_render(html),
        }


def main(argv: list[str]) -> None:
    robot = argv[0] if argv else "sprinta"
    m = measure(robot)
    print(
        f"modelgen report {robot}: {m['report_s']:.1f} s; report.html {m['html_mb']:.1f} MB, {m['figures']:.0f} figures"
    )
    print(
        f"headless Chromium (best of 3): first contentful paint {m.get('first_contentful_paint_ms', float('nan')):.0f} ms, "
        f"load {m['load_ms']:.0f} ms, every Plotly figure drawn {m['plots_drawn_ms']:.0f} ms"
    )


if __name__ == "__main__":
    main(sys.argv[1:])
