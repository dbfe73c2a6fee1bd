"""Figures of the report (matplotlib, Agg): each function takes computed results and returns PNG bytes.

Nothing here computes a number that the report states: the figures draw the simulation results,
the accuracy report and the budget report they are given.
"""

from __future__ import annotations

import io
import textwrap
from typing import Any

import matplotlib
import matplotlib.colors
import matplotlib.ticker
from matplotlib.figure import Figure

from modelgen.analysis.accuracy import AccuracyReport
from modelgen.control import ZoneCoordinates
from modelgen.sim.simulation import SimulationResult

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

Runs = list[tuple[str, SimulationResult]]  # (label, simulation) per controller


DPI = 120  # figures are shown at the page width (1200 px): sharp, legible at 100 % zoom
# Okabe and Ito's colour-blind-safe palette (yellow last: faint on white), with one marker per
# colour so that no two series share both
COLOURS = ["#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#F0E442"]
MARKERS = ["o", "s", "^", "D", "v", "P", "X", "h"]


OVERLAPS_KEY = "modelgen text overlaps"  # the PNG text chunk that lists a figure's overlapping labels


def _drawn_texts(fig) -> list:
    """Every text the figure draws: titles, axis and legend labels, annotations and the tick labels
    of ticks inside the view (matplotlib keeps labels of ticks it does not draw)."""
    from matplotlib.text import Text

    ticks = {}
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            eps = 1e-9 * max(abs(lo), abs(hi), 1.0)
            for tick in [*axis.get_major_ticks(), *axis.get_minor_ticks()]:
                inside = lo - eps <= tick.get_loc() <= hi + eps
                for label in (tick.label1, tick.label2):
                    ticks[id(label)] = inside and tick.get_visible()
    return [
        t
        for t in fig.findobj(Text)
        if t.get_visible() and t.get_text().strip() and ticks.get(id(t), True) and t.get_alpha() != 0
    ]


def text_overlaps(fig: Figure) -> list[str]:
    """Pairs of drawn texts whose boxes overlap by more than a pixel each way, as "a | b"."""
    fig.draw_without_rendering()  # lays the texts out
    return _overlapping(_text_boxes(fig))


def _text_boxes(fig: Figure) -> list:
    """(text, display box) of every drawn text, as the figure's last draw laid it out."""
    return [(t.get_text(), t.get_window_extent()) for t in _drawn_texts(fig)]


def _overlapping(boxes: list) -> list[str]:
    out = []
    for i, (a, ba) in enumerate(boxes):
        for b, bb in boxes[i + 1 :]:
            dx = min(ba.x1, bb.x1) - max(ba.x0, bb.x0)
            dy = min(ba.y1, bb.y1) - max(ba.y0, bb.y0)
            if dx > 1 and dy > 1:
                out.append(f"{a} | {b}")
    return out


def _png(fig) -> bytes:
    """The figure as PNG bytes, cropped to what it draws (plus savefig's padding), its overlapping
    labels recorded in a text chunk (png_overlaps reads it; tests fail on it) and no software
    version in it (the bytes depend on the pixels alone)."""
    from PIL import Image, PngImagePlugin

    # One raster draw at the saved resolution serves the overlap check, the crop and the pixels
    # (a figure with a text outside its canvas adds a layout pass and a second draw). The overlap
    # check's layout, the tight box's and savefig's draw were three passes for every figure: one
    # of four axes took 1.2-1.4 s that way, 0.7 s this way (2026-12-18).
    fig.set_dpi(DPI)
    fig.canvas.draw()
    boxes = _text_boxes(fig)
    overlaps = _overlapping(boxes)
    rgba = np.asarray(fig.canvas.buffer_rgba())
    height, width = rgba.shape[:2]
    pad = matplotlib.rcParams["savefig.pad_inches"]
    # a text outside the canvas (a title above it, a legend below it) makes matplotlib's tight box
    # the judge: it knows which texts take part in the layout (an mplot3d tick label far outside a
    # degenerate axis does not)
    outside = not all(b.x0 >= 0 and b.x1 <= width and b.y0 >= 0 and b.y1 <= height for _, b in boxes)
    box = fig.get_tightbbox(fig.canvas.get_renderer()).padded(pad) if outside else None
    buf = io.BytesIO()
    if box is None or (box.x0 >= 0 and box.y0 >= 0 and box.x1 * DPI <= width and box.y1 * DPI <= height):
        # the pixels unlike the background, plus savefig's padding
        background = np.round(np.asarray(matplotlib.colors.to_rgba(fig.get_facecolor())) * 255).astype(np.uint8)
        drawn = np.any(rgba != background, axis=2)
        rows, cols = np.flatnonzero(drawn.any(axis=1)), np.flatnonzero(drawn.any(axis=0))
        if rows.size == 0:  # nothing drawn: the whole canvas
            rows, cols = np.array([0, height - 1]), np.array([0, width - 1])
        margin = int(round(pad * DPI))
        top, bottom = max(rows[0] - margin, 0), min(rows[-1] + 1 + margin, height)
        left, right = max(cols[0] - margin, 0), min(cols[-1] + 1 + margin, width)
        info = PngImagePlugin.PngInfo()
        if overlaps:
            info.add_text(OVERLAPS_KEY, "; ".join(overlaps))
        Image.fromarray(rgba[top:bottom, left:right]).save(buf, format="png", pnginfo=info, dpi=(DPI, DPI))
    else:  # savefig draws the figure again on a canvas that holds the tight box
        metadata: dict[str, str | None] = {"Software": None}
        if overlaps:
            metadata[OVERLAPS_KEY] = "; ".join(overlaps)
        fig.savefig(buf, format="png", dpi=DPI, bbox_inches=box, metadata=metadata)
    plt.close(fig)
    return buf.getvalue()


def png_overlaps(png: bytes) -> list[str]:
    """The overlapping labels a figure of this module recorded in its PNG (none: [])."""
    from PIL import Image

    text = Image.open(io.BytesIO(png)).info.get(OVERLAPS_KEY, "")
    return [x for x in text.split("; ") if x]


def pct_norm(stats: dict, key: str = "rms_pct_limit") -> float:
    """One number per model and case: the RMS over motors of each motor's % of its limit."""
    v = np.asarray(stats[key])
    return float(np.sqrt(np.mean(v**2)))


# ---------------------------------------------------------------------------- model accuracy


def accuracy_bars(acc: AccuracyReport, motor_names: list[str]) -> bytes:
    cases = [c["name"] for c in acc.cases]
    models = list(acc.models)
    fig, axes = plt.subplots(1, len(cases), figsize=(4.2 * len(cases), 3.6), sharey=False)
    axes = np.atleast_1d(axes)
    width = 0.8 / len(models)
    for ax, case in zip(axes, cases):
        x = np.arange(len(motor_names))
        for m, model in enumerate(models):
            r = acc.row(model, case)
            ax.bar(
                x + (m - (len(models) - 1) / 2) * width,
                r.total["rms_pct_limit"],
                width,
                label=model,
                color=COLOURS[m % len(COLOURS)],
            )
        ax.set_xticks(x, motor_names)
        ax.set_title(case)
        ax.set_ylabel("RMS torque error, % of limit")
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("Simplified models against the full model", y=1.03)
    return _png(fig)


def term_contributions(acc: AccuracyReport) -> bytes:
    cases = [c["name"] for c in acc.cases]
    models = list(acc.models)
    ncols = min(len(models), 4)
    nrows = -(-len(models) // ncols)
    fig, grid = plt.subplots(nrows, ncols, figsize=(3.6 * ncols, 3.2 * nrows), sharey=True, squeeze=False)
    for ax in grid.flat[len(models) :]:
        ax.set_visible(False)
    axes = grid.flat[: len(models)]
    terms = ("inertia", "coriolis", "gravity")
    width = 0.8 / len(terms)
    for ax, model in zip(axes, models):
        x = np.arange(len(cases))
        for t, term in enumerate(terms):
            vals = [pct_norm(getattr(acc.row(model, c), term)) for c in cases]
            ax.bar(x + (t - 1) * width, vals, width, label=term, color=COLOURS[t])
        ax.set_xticks(x, [c.replace("_", "\n") for c in cases], fontsize=8)
        ax.set_title(model)
        ax.grid(axis="y", alpha=0.3)
    for row in grid:
        row[0].set_ylabel("RMS error per term,\n% of limit (RMS over motors)")
    axes[0].legend(fontsize=8)
    fig.suptitle("Which term contributes what: (M_s - M) qdd, c_s - C qd, -G")
    fig.tight_layout()
    return _png(fig)


def cost_tradeoff(points: list[tuple], front: tuple[list[int], list[int]] = ([], [])) -> bytes:
    """points: (label, arithmetic ops, M4 instructions or None, error on tests %, error on workspace %);
    ``front``: the indices on the Pareto front of each panel, joined by a line."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, idx, title, on in (
        (axes[0], 3, "along the test trajectories", front[0]),
        (axes[1], 4, "over the workspace sample", front[1]),
    ):
        xs = [p[2] if p[2] is not None else p[1] for p in points]
        for k, p in enumerate(points):
            ax.scatter(
                [xs[k]],
                [p[idx]],
                s=110 if k in on else 55,
                marker=MARKERS[k % len(MARKERS)],
                color=COLOURS[k % len(COLOURS)],
                edgecolors="black" if k in on else "none",
                linewidths=1.2,
                zorder=3,
                label=f"{p[0]} ({p[1]} ops)" + (", on the front" if k in on else ""),
            )
        if on:
            ax.plot(
                [xs[k] for k in on],
                [points[k][idx] for k in on],
                "k-",
                lw=0.8,
                alpha=0.6,
                zorder=2,
                label="Pareto front",
            )
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.legend(fontsize=7)
        ax.set_xlabel(
            "Cortex-M4 instructions per call (worst case)"
            if all(p[2] is not None for p in points)
            else "cost (M4 instructions, or operations where not measured)"
        )
        ax.set_ylabel("RMS torque error, % of limit (RMS over motors)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    fig.suptitle("Cost against accuracy of each inverse-dynamics model (black edges: the Pareto front)", y=1.03)
    return _png(fig)


def zone_occupancy(test: str, rows: list[tuple[str, dict]], motor_names: list[str]) -> bytes:
    """Stacked shares of controller samples in zones 1/2/3 per motor, and in each Psi region, per run."""
    bars = len(rows) * len(motor_names)
    fig, axes = plt.subplots(1, 2, figsize=(11, 1.0 + 0.22 * bars), gridspec_kw={"width_ratios": [3, 1]})
    colours = ("#4c72b0", "#dd8452", "#c44e52")
    labels, bottoms = [], []
    for label, occ in rows:
        for m, shares in zip(motor_names, occ["zone_pct"]):
            labels.append(f"{label} {m}")
            bottoms.append(shares)
    y = np.arange(len(labels))
    left = np.zeros(len(labels))
    for z in range(3):
        width = np.array([b[z] for b in bottoms])
        axes[0].barh(y, width, left=left, color=colours[z], label=f"zone {z + 1}")
        left += width
    axes[0].set_yticks(y, labels, fontsize=6)
    axes[0].invert_yaxis()
    axes[0].set_xlabel("% of controller samples")
    axes[0].legend(fontsize=7, ncol=3, loc="lower right")
    axes[0].set_title(f"{test}: zones of the phase plane")
    y2 = np.arange(len(rows))
    left = np.zeros(len(rows))
    for r, (name, colour) in enumerate((("inside", "#55a868"), ("transition", "#ccb974"), ("outside", "#8172b3"))):
        width = np.array([occ["psi_region_pct"][r] for _, occ in rows])
        axes[1].barh(y2, width, left=left, color=colour, label=name)
        left += width
    axes[1].set_yticks(y2, [lab for lab, _ in rows], fontsize=6)
    axes[1].invert_yaxis()
    axes[1].set_xlabel("% of samples")
    axes[1].legend(fontsize=6, loc="lower right")
    axes[1].set_title("Psi")
    fig.tight_layout()
    return _png(fig)


def pattern_study(acc: AccuracyReport) -> bytes:
    patterns = list(dict.fromkeys(s.pattern for s in acc.study))
    samples = list(dict.fromkeys(s.sample for s in acc.study))
    tests = [c["name"] for c in acc.cases if c["name"] != "workspace"]
    panels = ("tests", "workspace") if tests else ("workspace",)  # no study file: no tests
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 3.8), squeeze=False)
    axes = axes[0]
    width = 0.8 / len(samples)
    for ax, which in zip(axes, panels):
        x = np.arange(len(patterns))
        for k, sample in enumerate(samples):
            vals = []
            for p in patterns:
                row = next(s for s in acc.study if s.pattern == p and s.sample == sample)
                if which == "tests":
                    vals.append(float(np.sqrt(np.mean([pct_norm(row.errors[t]) ** 2 for t in tests]))))
                else:
                    vals.append(pct_norm(row.errors["workspace"]))
            ax.bar(x + (k - (len(samples) - 1) / 2) * width, vals, width, label=f"fitted on {sample}", color=COLOURS[k])
        ax.set_xticks(x, [textwrap.fill(p, 14) for p in patterns], fontsize=8)
        ax.set_ylabel("RMS torque error, % of limit")
        ax.set_title("evaluated " + ("on the test trajectories" if which == "tests" else "on the workspace sample"))
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("eq96: sparsity pattern and averaging sample", y=1.03)
    return _png(fig)


# ---------------------------------------------------------------------------- controllers


def _runs_axes(n, title, ylabel, height=2.2):
    fig, axes = plt.subplots(n, 1, figsize=(9, height * n), sharex=True)
    axes = np.atleast_1d(axes)
    fig.suptitle(title)
    for ax, lab in zip(axes, ylabel):
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("t (s)")
    return fig, axes


def motor_tracking(test: str, runs: Runs, motor_names: list[str], units: list[str]) -> bytes:
    """``units``: each motor's position unit (rad, or m for a linear motor)."""
    n = len(motor_names)
    fig, axes = _runs_axes(
        n, f"{test}: demand and response in motor coordinates", [f"{m} ({u})" for m, u in zip(motor_names, units)]
    )
    first = runs[0][1]
    for i, ax in enumerate(axes):
        ax.plot(first.t, first.q_demand[:, i], "k--", lw=1.2, label="demand")
        for k, (label, res) in enumerate(runs):
            ax.plot(res.t, res.q[:, i], color=COLOURS[k], lw=0.9, label=label)
    axes[0].legend(fontsize=7, ncol=len(runs) + 1)
    return _png(fig)


def error_counts(res: SimulationResult, cpr: np.ndarray) -> np.ndarray:
    """E = q_d - q per sample and motor, in encoder counts."""
    return (res.q_demand - res.q) * cpr


def position_errors(test: str, runs: Runs, motor_names: list[str], cpr: np.ndarray) -> bytes:
    n = len(motor_names)
    fig, axes = _runs_axes(n, f"{test}: position error E = q_d - q", [f"{m} (counts)" for m in motor_names])
    errors = [error_counts(res, cpr) for _, res in runs]
    for i, ax in enumerate(axes):
        for k, (label, res) in enumerate(runs):
            ax.plot(res.t, errors[k][:, i], color=COLOURS[k], lw=0.8, label=label)
    axes[0].legend(fontsize=7, ncol=len(runs))
    return _png(fig)


INTERACTIVE_POINTS = 2000  # per trace at most: a page of three tests stays a few MB


def position_errors_spec(test: str, runs: Runs, motor_names: list[str], cpr: np.ndarray) -> dict[str, Any]:
    """The data of :func:`position_errors` as a Plotly figure (one stacked panel per motor, one trace
    per run and motor, every k-th sample so a trace has at most INTERACTIVE_POINTS)."""
    n = len(motor_names)
    data = []
    for k, (label, res) in enumerate(runs):
        step = max(1, -(-len(res.t) // INTERACTIVE_POINTS))
        t = np.round(res.t[::step], 5).tolist()
        errors = error_counts(res, cpr)[::step]
        for i in range(n):
            data.append(
                {
                    "type": "scatter",
                    "mode": "lines",
                    "x": t,
                    "y": np.round(errors[:, i], 2).tolist(),
                    "name": label,
                    "legendgroup": label,
                    "showlegend": i == 0,
                    "line": {"color": COLOURS[k % len(COLOURS)], "width": 1.2},
                    "xaxis": "x",
                    "yaxis": "y" if i == 0 else f"y{i + 1}",
                }
            )
    layout: dict[str, Any] = {
        "title": {"text": f"{test}: position error E = q_d - q"},
        "height": 220 * n + 80,
        "margin": {"l": 70, "r": 20, "t": 50, "b": 40},
        "grid": {"rows": n, "columns": 1, "pattern": "coupled"},
        "xaxis": {"title": {"text": "t (s)"}},
        "legend": {"orientation": "h", "y": -0.08},
    }
    for i, m in enumerate(motor_names):
        layout["yaxis" if i == 0 else f"yaxis{i + 1}"] = {"title": {"text": f"{m} (counts)"}}
    return {"data": data, "layout": layout}


def torque_demands(test: str, runs: Runs, motor_names: list[str], limits: np.ndarray, units: list[str]) -> bytes:
    """``units``: each motor's torque unit (N m, or N for a linear motor)."""
    n = len(motor_names)
    fig, axes = _runs_axes(
        n,
        f"{test}: torque demands (applied, after quantisation and saturation)",
        [f"{m} ({u})" for m, u in zip(motor_names, units)],
    )
    for i, ax in enumerate(axes):
        for k, (label, res) in enumerate(runs):
            ax.plot(res.t, res.tau[:, i], color=COLOURS[k], lw=0.7, label=label)
        for s in (-1, 1):
            ax.axhline(s * limits[i], color="grey", ls=":", lw=1)
    axes[0].legend(fontsize=7, ncol=len(runs))
    return _png(fig)


def phase_plane(test: str, runs: Runs, motor_names: list[str], zones: dict | None) -> bytes:
    """Tracking error theta~ = q - q_d against its rate, with the Gamma and Delta zones of `zones`
    (per motor: gamma (rad), delta (phase-plane distance), lambda (1/s)) when given."""
    n = len(motor_names)
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.8))
    axes = np.atleast_1d(axes)
    for i, ax in enumerate(axes):
        for k, (label, res) in enumerate(runs):
            e = res.q[:, i] - res.q_demand[:, i]
            ed = res.qd[:, i] - res.qd_demand[:, i]
            ax.plot(e, ed, color=COLOURS[k], lw=0.6, label=label)
        if zones:
            g, d, lam = zones["gamma"][i], zones["delta"][i], zones["lam"][i]
            ylim = ax.get_ylim()
            xlim = ax.get_xlim()
            xlim = (min(xlim[0], -1.15 * g), max(xlim[1], 1.15 * g))  # the Gamma zone stays in view
            for s in (-1, 1):
                ax.axvline(s * g, color="k", ls="--", lw=0.9, label="Gamma" if s == 1 else None)
                xs = np.array([min(xlim[0], -g), max(xlim[1], g)])
                ax.plot(
                    xs,
                    -lam * xs + s * d * np.sqrt(1 + lam * lam),
                    color="k",
                    ls=":",
                    lw=0.9,
                    label="Delta strip" if s == 1 else None,
                )
            ax.plot(xs, -lam * xs, color="grey", lw=0.6, label="S = 0")
            ax.set_xlim(xlim)
            ax.set_ylim(ylim)
        ax.set_title(motor_names[i])
        ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(5))
        ax.set_xlabel("theta~ = q - q_d (rad)")
        ax.set_ylabel("d theta~/dt (rad/s)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(
        f"{test}: phase plane of the tracking error" + (" with the Gamma/Delta zones of Controller 2" if zones else "")
    )
    return _png(fig)


def psi_circle(
    test: str, runs: Runs, cpr: np.ndarray, circles: list[tuple[str, dict]], coords: ZoneCoordinates
) -> bytes:
    """``circles``: (placement label, {radius, centre_a, centre_b[, inner, outer]}) for each placement
    drawn; ``coords``: the zone coordinates (:class:`modelgen.control.laws.ZoneCoordinates`)."""
    fig, ax = plt.subplots(figsize=(6, 5))
    first = runs[0][1]
    da, db = coords.of(first.q_demand, cpr)
    ax.plot(da, db, "k--", lw=1.2, label="demand")
    for k, (label, res) in enumerate(runs):
        ax.plot(*coords.of(res.q, cpr), color=COLOURS[k], lw=0.8, label=label)
    th = np.linspace(0, 2 * np.pi, 200)
    for j, (placement, psi) in enumerate(circles):
        colour = ("#444444", "#bb5500")[j % 2]
        for r, style, lab in (
            (psi["radius"], "-", f"Psi ({placement})"),
            (psi.get("inner"), ":", f"Circles 1 and 2 ({placement})"),
            (psi.get("outer"), ":", None),
        ):
            if r:
                ax.plot(
                    psi["centre_a"] + r * np.cos(th),
                    psi["centre_b"] + r * np.sin(th),
                    color=colour,
                    ls=style,
                    lw=1,
                    label=lab,
                )
        ax.plot([psi["centre_a"]], [psi["centre_b"]], "+", color=colour)
    ax.set_xlabel(f"{coords.labels[0]} (counts)")
    ax.set_ylabel(f"{coords.labels[1]} (counts)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"{test}: differential motor coordinates and the workspace circle Psi")
    return _png(fig)


def end_point_path(test: str, demand_mm: np.ndarray, paths_mm: list[tuple[str, np.ndarray]]) -> bytes:
    fig = plt.figure(figsize=(13, 4.2))
    views = ((0, 1, "top view (X-Y)"), (0, 2, "front view (X-Z)"))
    for k, (a, b, title) in enumerate(views):
        ax = fig.add_subplot(1, 3, k + 1)
        ax.plot(demand_mm[:, a], demand_mm[:, b], "k--", lw=1.2, label="demand")
        for j, (label, p) in enumerate(paths_mm):
            ax.plot(p[:, a], p[:, b], color=COLOURS[j], lw=0.8, label=label)
        ax.set_xlabel("XYZ"[a] + " (mm)")
        ax.set_ylabel("XYZ"[b] + " (mm)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.set_title(title)
    ax = fig.add_subplot(1, 3, 3, projection="3d")
    ax.plot(demand_mm[:, 0], demand_mm[:, 1], demand_mm[:, 2], "k--", lw=1.2, label="demand")
    for j, (label, p) in enumerate(paths_mm):
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=COLOURS[j], lw=0.8, label=label)
    for axis in (ax.xaxis, ax.yaxis, ax.zaxis):  # fewer ticks: a 3D panel's tick labels crowd
        axis.set_major_locator(matplotlib.ticker.MaxNLocator(4))
    # mplot3d puts axis labels on the tick labels unless padded
    ax.set_xlabel("X (mm)", labelpad=12)
    ax.set_ylabel("Y (mm)", labelpad=14)
    ax.set_zlabel("Z (mm)", labelpad=14)
    ax.set_title("3D")
    fig.axes[0].legend(fontsize=7)
    fig.suptitle(f"{test}: end point path against the demand", y=1.02)
    fig.subplots_adjust(wspace=0.35)
    return _png(fig)


# ---------------------------------------------------------------------------- transmission


def transmission_law(drives: list[tuple[str, Any]]) -> bytes:
    """drives: (name, law) pairs of gimbal drives; figure 2: output angle and reduction ratio."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    u = np.linspace(-np.pi, np.pi, 721)
    for k, (name, law) in enumerate(drives):
        lo, hi = law.branch
        on = (u >= lo) & (u <= hi)
        for ax, y in ((axes[0], np.degrees(law.output(u))), (axes[1], law.ratio(u))):
            ax.plot(np.degrees(u), y, color=COLOURS[k], lw=0.8, alpha=0.35)
            ax.plot(np.degrees(u[on]), y[on], color=COLOURS[k], lw=2, label=f"{name} (branch used)")
    axes[0].set_ylabel("output angle (deg)")
    axes[1].set_ylabel("reduction ratio d theta / du")
    for ax in axes:
        ax.set_xlabel("input angle u (deg)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Gimbal drive: output angle and reduction ratio against the input angle (figure 2)", y=1.03)
    return _png(fig)


def motor_demands(tests: list[tuple], motor_names: list[str], limits: np.ndarray, velocity_limits: np.ndarray) -> bytes:
    """tests: (name, t, tau (k, n), qd (k, n)) along each test's demand."""
    n = len(motor_names)
    fig, axes = plt.subplots(2, n, figsize=(4.2 * n, 6), sharex=False)
    for i in range(n):
        for k, (name, t, tau, qd) in enumerate(tests):
            axes[0, i].plot(t, tau[:, i], color=COLOURS[k], lw=0.9, label=name)
            axes[1, i].plot(t, qd[:, i], color=COLOURS[k], lw=0.9, label=name)
        for s in (-1, 1):
            axes[0, i].axhline(s * limits[i], color="grey", ls=":", lw=1)
            axes[1, i].axhline(s * velocity_limits[i], color="grey", ls=":", lw=1)
        axes[0, i].set_title(motor_names[i])
        axes[0, i].set_ylabel("torque (N m)")
        axes[1, i].set_ylabel("speed (rad/s)")
        axes[1, i].set_xlabel("t (s)")
        for ax in axes[:, i]:
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(
        "What the tests ask of each motor: full-model torque and motor speed along the demand (dotted: limits)"
    )
    fig.tight_layout()
    return _png(fig)


# ---------------------------------------------------------------------------- stored studies


def monte_carlo_boxes(rows: list[dict[str, Any]], motor_names: list[str], bound: float) -> bytes:
    """Box plots of |E|max per motor over the draws, one panel per test, one box per controller."""
    tests = list(dict.fromkeys(r["test"] for r in rows))
    fig, axes = plt.subplots(1, len(tests), figsize=(3.6 * len(tests), 3.2), squeeze=False)
    for ax, test in zip(axes[0], tests):
        mine = [r for r in rows if r["test"] == test]
        width = 0.8 / max(1, len(mine))
        for k, r in enumerate(mine):
            samples = np.asarray(r["max_samples"], dtype=float)
            pos = np.arange(len(motor_names)) + (k - (len(mine) - 1) / 2) * width
            ax.boxplot(
                [samples[:, i] for i in range(len(motor_names))],
                positions=pos,
                widths=width * 0.9,
                patch_artist=True,
                boxprops={"facecolor": COLOURS[k % len(COLOURS)], "alpha": 0.6},
                medianprops={"color": "black"},
                flierprops={"markersize": 2},
                manage_ticks=False,
            )
            ax.plot([], [], color=COLOURS[k % len(COLOURS)], lw=6, alpha=0.6, label=f"{r['controller']} ({r['model']})")
        ax.axhline(bound, color="grey", lw=0.8, ls="--")
        ax.set_xticks(range(len(motor_names)), motor_names)
        ax.set_yscale("log")
        ax.set_title(test, fontsize=9)
        ax.set_ylabel("|E|max (counts)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=7, loc="lower center", ncol=len(labels), bbox_to_anchor=(0.5, -0.06))
    fig.tight_layout()
    return _png(fig)


def sensitivity_lines(rows: list[dict[str, Any]], tests: list[str]) -> bytes:
    """Summed integral |E| and the largest |E|max against each parameter's scale (log-log)."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.0))
    for k, name in enumerate(dict.fromkeys(r["parameter"] for r in rows)):
        mine = sorted((r for r in rows if r["parameter"] == name), key=lambda r: r["factor"])
        x = [r["factor"] for r in mine]
        axes[0].plot(
            x, [sum(r["tests"][t]["integral_sum"] for t in tests) for r in mine], "o-", color=COLOURS[k], label=name
        )
        axes[1].plot(x, [max(r["tests"][t]["max"] for t in tests) for r in mine], "o-", color=COLOURS[k], label=name)
    factors = sorted({r["factor"] for r in rows})
    for ax, label in zip(axes, ("summed integral |E| (counts s)", "largest |E|max (counts)")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xticks(factors, [f"{f:g}" for f in factors])
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("scale of the data file's value")
        ax.set_ylabel(label)
        ax.grid(True, which="both", lw=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return _png(fig)


def mode_sweep_lines(body: dict[str, Any]) -> bytes:
    """A vibration study's sweep: per test the two laws' |E|max ratio on the swept motor against the
    mode frequency, the measured ratio dashed; beside it the fitted controller's J (log-log)."""
    sweep = body["rows"]
    x = [p["frequency_hz"] for p in sweep]
    a, b = body["ratio_of"]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.0))
    for k, test in enumerate(body["measured_ratio"]):
        colour = COLOURS[k % len(COLOURS)]
        axes[0].plot(x, [p["ratio"][test] for p in sweep], "o-", color=colour, label=test)
        axes[0].axhline(body["measured_ratio"][test], color=colour, lw=0.8, ls="--")
    axes[0].set_ylabel(f"{b} / {a} |E|max, q{body['sweep_motor']}")
    axes[0].set_ylim(0.0, max(1.2, *(p["ratio"][t] for p in sweep for t in body["measured_ratio"])) * 1.05)
    axes[0].legend(fontsize=7, title="simulated (dashed: measured)", title_fontsize=7, loc="center right")
    axes[1].plot(x, [p["fitted_cost"] for p in sweep], "o-", color="0.3")
    axes[1].axhline(body["fit"]["cost_without_modes"], color="0.3", lw=0.8, ls="--")
    axes[1].set_ylabel("J of the fitted column\n(dashed: without a mode)")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xticks(x, [f"{f:g}" for f in x])
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel(f"q{body['sweep_motor']} mode frequency (Hz)")
        ax.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    return _png(fig)


def identified_torques(series: dict[str, list[Any]], motor_names: list[str]) -> bytes:
    """Measured torque of a held-out log beside the CAD model's and the identified model's, per motor."""
    t = np.asarray(series["t"])
    n = len(motor_names)
    fig, axes = plt.subplots(n, 1, figsize=(8, 1.9 * n + 0.4), sharex=True, squeeze=False)
    for i, ax in enumerate(axes[:, 0]):
        ax.plot(t, np.asarray(series["measured"])[:, i], color="0.2", lw=1.2, label="measured")
        ax.plot(t, np.asarray(series["cad"])[:, i], color=COLOURS[1], lw=0.9, ls="--", label="CAD model")
        ax.plot(t, np.asarray(series["physical"])[:, i], color=COLOURS[0], lw=0.9, label="identified")
        ax.set_ylabel(f"{motor_names[i]} (N m)")
        ax.grid(True, lw=0.3)
    axes[0, 0].legend(fontsize=7, ncol=3, loc="upper right")
    axes[-1, 0].set_xlabel("t (s)")
    fig.tight_layout()
    return _png(fig)


def pil_instructions(rows: list[dict[str, Any]], sweep_worst: dict[str, int]) -> bytes:
    """Each sample's step instructions on the Cortex-M4F along each test, with the budget sweep's
    worst case of the same step (dashed) where it was measured."""
    tests = list(dict.fromkeys(r["test"] for r in rows))
    fig, axes = plt.subplots(len(tests), 1, figsize=(9, 2.2 * len(tests)), squeeze=False)
    for ax, test in zip(axes[:, 0], tests):
        for k, r in enumerate(r for r in rows if r["test"] == test):
            counts = np.asarray(r["per_sample"], dtype=float)
            t = np.arange(len(counts)) * float(r["sample_period"])
            colour = COLOURS[k % len(COLOURS)]
            ax.plot(t, counts, lw=0.6, color=colour, label=f"{r['controller']} ({r['model']})")
            if r["c_name"] in sweep_worst:
                ax.axhline(sweep_worst[r["c_name"]], color=colour, lw=0.8, ls="--")
        ax.set_title(test, fontsize=9)
        ax.set_ylabel("instructions")
    axes[-1, 0].set_xlabel("t (s)")
    axes[0, 0].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return _png(fig)
