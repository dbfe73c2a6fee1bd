"""Running simulations for a robot: one controller on one test, and the thesis's tables 2-4."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

from .controllers import build_controller
from .description import Robot
from .dynamics import derive
from .functions import build_model_functions
from .simplified import fit_family
from .simulation import SimulationConfig, simulate
from .trajectory import make_trajectory

# MODELLING.md section 4: the thesis's real-robot results (counts, counts s, mm)
THESIS = {
    "straight_line": {"max": {"pid": [969, 2661, 10053], "controller1": [629, 1936, 5766],
                              "controller2": [628, 1949, 2301]},
                      "integral": {"pid": [229, 802, 2708], "controller1": [228, 774, 1506],
                                   "controller2": [237, 781, 885]},
                      "cartesian": {"pid": 39, "controller1": 25, "controller2": 10}},
    "goalpost": {"max": {"pid": [1942, 6826, 10209], "controller1": [1135, 9339, 6020],
                         "controller2": [1125, 8381, 2122]},
                 "integral": {"pid": [550, 2110, 2784], "controller1": [352, 1735, 1714],
                              "controller2": [333, 1491, 693]},
                 "cartesian": {"pid": 35, "controller1": 25, "controller2": 12}},
    "circle": {"max": {"pid": [1392, 3792, 3996], "controller1": [668, 3998, 3369],
                       "controller2": [545, 3567, 1675]},
               "integral": {"pid": [446, 1047, 1108], "controller1": [228, 1099, 775],
                            "controller2": [192, 1024, 558]},
               "cartesian": {"pid": 9, "controller1": 15, "controller2": 7}},
}


TABLE_CONTROLLERS = (("pid", None), ("controller1", "simplified"), ("controller1", "full"),
                     ("controller2", "simplified"), ("controller2", "full"))
CHAPTER5_CONTROLLERS = ("vsc_fixed", "vsc_indexed", "vsc_integral", "slotine_boundary")


@dataclass
class Study:
    robot: Robot
    gains: str | None = None  # controller data file (default: the robot's built-in one)

    @cached_property
    def model(self):
        return derive(self.robot)

    @cached_property
    def family(self):
        return fit_family(self.model)

    @cached_property
    def specs(self):
        return build_model_functions(self.model, self.family)

    @cached_property
    def _runs(self) -> dict:
        return {}

    def run(self, controller: str, trajectory: str, model: str = "simplified", model_scale: float = 1.0,
            config: SimulationConfig = SimulationConfig(), gains=None):
        """One closed-loop simulation (memoised: the tables and reports reuse the same runs)."""
        gains = gains or self.gains
        key = (controller, trajectory, model, model_scale, config, gains)
        if key not in self._runs:
            self._runs[key] = self._run(controller, trajectory, model, model_scale, config, gains)
        return self._runs[key]

    def _run(self, controller, trajectory, model, model_scale, config, gains):
        ctl = build_controller(self.robot, controller, self.specs, self.family, model=model, model_scale=model_scale,
                               gains_path=gains, symbolic_model=self.model)
        traj = make_trajectory(self.robot, trajectory)
        return simulate(self.robot, self.specs, ctl, traj, config)

    def comparison_plan(self) -> list[tuple]:
        """(test, controller, model, model_scale, config) of the robot's controller comparison: the
        thesis's tables 2-4 for the SPRINTA, the chapter-5 simulation study (20 % model error, ideal
        sensing) for the planar arm."""
        if self.robot.n == 3:
            return [(t, c, m or "simplified", 1.0, SimulationConfig()) for t in THESIS for c, m in TABLE_CONTROLLERS]
        cfg = SimulationConfig(quantise_encoder=False, quantise_command=False, decimation=20)
        return [("chapter5", c, "full", 1.2, cfg) for c in CHAPTER5_CONTROLLERS]

    def comparison(self, progress=None) -> list[dict]:
        """One row per run of :meth:`comparison_plan`, with its metrics and, for the SPRINTA, the thesis's numbers."""
        if self.robot.n == 3:
            return self.thesis_tables(progress)
        rows = []
        for test, ctl, model, scale, cfg in self.comparison_plan():
            res = self.run(ctl, test, model, scale, cfg)
            rows.append({"test": test, "controller": ctl, "model": model, "model_scale": scale,
                         "metrics": res.metrics, "thesis": None})
            if progress:
                progress(test, ctl, model)
        return rows

    def result(self, row: dict):
        """The memoised simulation behind a row of :meth:`comparison`."""
        for test, ctl, model, scale, cfg in self.comparison_plan():
            if (test, ctl) == (row["test"], row["controller"]) and model == (row["model"] if row["model"] != "-"
                                                                             else "simplified"):
                return self.run(ctl, test, model, scale, cfg)
        raise KeyError(row)

    def thesis_tables(self, progress=None) -> list[dict]:
        rows = []
        for test in THESIS:
            for ctl, model in TABLE_CONTROLLERS:
                res = self.run(ctl, test, model or "simplified")
                rows.append({"test": test, "controller": ctl, "model": model or "-", "metrics": res.metrics,
                             "thesis": {k: THESIS[test][k][ctl] for k in ("max", "integral", "cartesian")}})
                if progress:
                    progress(test, ctl, model)
        return rows


def format_tables(rows: list[dict]) -> str:
    out = []
    for test in THESIS:
        out.append(f"\n{test}: |E|max (counts) and integral |E| dt (counts s) per motor, max Cartesian deviation (mm)")
        out.append(f"{'controller':26s} {'|E|max sim':>24s} {'thesis':>20s} {'int|E| sim':>24s} {'thesis':>18s} "
                   f"{'mm sim':>7s} {'thesis':>6s}")
        for r in (x for x in rows if x["test"] == test):
            m, th = r["metrics"], r["thesis"]
            label = r["controller"] + ("" if r["model"] == "-" else f" ({r['model']})")
            fmt = lambda v: "/".join(f"{x:.0f}" for x in v)  # noqa: E731
            out.append(f"{label:26s} {fmt(m['abs_error_max_counts']):>24s} {fmt(th['max']):>20s} "
                       f"{fmt(m['abs_error_integral_counts_s']):>24s} {fmt(th['integral']):>18s} "
                       f"{m['cartesian_deviation_max_mm']:7.1f} {th['cartesian']:6.0f}")
    return "\n".join(out)
