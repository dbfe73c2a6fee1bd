"""`modelgen init`: the first data files of a robot of the user's own, from its own model.

A description (or a URDF) says what the arm is; the controller, study, plant and budget files say
how it is controlled, tested, simulated and held to a budget. Writing those by hand means learning
four formats before the first simulation, so this writes commented files that work at once:

- controllers: every registered law the description can build (the model-free ones always; the
  laws with a feedforward model where it has ``[simplified]``), its gains by its tuning rule
  (:data:`modelgen.control.TuningRule`) at one stated bandwidth on *this* robot's average motor
  inertias, bounds and windups as stated shares of *its* torque limits;
- a study on ``joint_sweep`` (and any user trajectories given), comparing PID with the model laws;
- a plant file with the rigid ``ideal`` profile and a ``realistic`` one whose friction, current
  loop, delay and noise are stated shares of the robot's own limits;
- a budget file from this robot's generated code measured on the generic Cortex-M4F target, with
  a stated margin.

A file that exists is kept; ``force`` replaces only files modelgen wrote and nobody changed since
(the sidecar of :func:`modelgen.fileio.write_file_atomically` records their content; they also open
with :data:`WRITTEN_BY` for the reader). Nothing is written unless every file could be made.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from modelgen.control import TuningRule, registry
from modelgen.description import Robot
from modelgen.description.citations import cited
from modelgen.errors import ModelgenError
from modelgen.fileio import file_written_by_modelgen, write_file_atomically
from modelgen.model.bundle import DerivedModel
from modelgen.model.sampling import random_motor_states

WRITTEN_BY = "# Written by `modelgen init`"

# the starter's choices, each stated in the file it lands in
BOUND_SHARE = 0.05  # fixed sliding-mode bound k: this share of each motor's torque limit
WINDUP_SHARE = 0.2  # |ki z| clamp: this share of each torque limit
INERTIA_SAMPLES = 200  # random states the average motor inertia is taken over
BUDGET_MARGIN = 0.10  # on every measured Cortex-M4F count


@dataclass(frozen=True)
class StarterOptions:
    bandwidth: float = 20.0  # rad/s, the closed-loop bandwidth every rule is evaluated at
    sample_period: float = 1e-3  # s
    trajectories: tuple[str, ...] = ()  # CSV files the study runs beside joint_sweep (paths as written)
    budgets: bool = True  # measure the generated code for the budget file
    force: bool = False  # replace files an earlier `modelgen init` wrote


@dataclass
class StarterResult:
    written: list[Path] = field(default_factory=list)
    kept: list[tuple[Path, str]] = field(default_factory=list)  # path, why
    notes: list[str] = field(default_factory=list)


def average_motor_inertia(derived: DerivedModel, count: int = INERTIA_SAMPLES) -> np.ndarray:
    """The diagonal of the motor-space M(q) averaged over random states inside the ranges (what the
    tuning rules take as each axis's inertia, the reflected rotor and link inertia together)."""
    q, _, _ = random_motor_states(derived.robot, count, seed=11)
    ref = derived.model.reference
    return np.mean([np.diag(ref.mass_matrix(x)) for x in q], axis=0)


def motor_position_range(robot: Robot, count: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    """Each motor's smallest and largest position over random joint states inside the ranges."""
    q, _, _ = random_motor_states(robot, count, seed=12)
    return q.min(axis=0), q.max(axis=0)


def _per_motor(values: Any) -> list[float]:
    return [float(f"{float(v):.6g}") for v in values]


def law_table(robot: Robot, law_name: str, inertia: np.ndarray, options: StarterOptions) -> dict[str, Any]:
    """One law's starter table: its rule at the bandwidth, bounds and windups from the limits."""
    law = registry()[law_name]
    w, n = options.bandwidth, robot.n
    limits = robot.torque_limits
    rule: dict[str, Any] = {}
    if law.tuning is TuningRule.JOINT_PD:
        rule = {"kp": inertia * w**2, "kd": 2 * inertia * w, "ki": inertia * w**3 / 4}
    elif law.tuning is TuningRule.OUTER_LOOP:
        rule = {"kp": [w**2] * n, "kd": [2 * w] * n, "ki": [w**3 / 8] * n}
    else:
        rule = {
            "lam": [w] * n,
            "k1": inertia * w**2,
            "k2": 2 * inertia * w,
            "ki": inertia * w**3 / 4,
            "kr": 2 * inertia * w,
        }
    counts = robot.counts_per_unit
    lo, hi = motor_position_range(robot)
    psi_span = float(np.min(((hi - lo) * counts)[:2])) if n >= 2 else 0.0
    defaults: dict[str, Any] = {
        "windup": WINDUP_SHARE * limits,
        "k": BOUND_SHARE * limits,
        "phi": [0.05] * n,  # rad/s, the boundary layer's width in S
        "a": [0.05] * n,
        "b": [1.0] * n,
        "gamma": 0.5 if not law.zones else [0.002] * n,
        "delta": [0.05] * n,
        "k1_zone2": [0.8] * n,
        "k1_zone1": [0.5] * n,
        "k2_zone3": [0.5] * n,
        "psi_k1_divisor": [2.0] * n,
        "psi_k2_divisor": [2.0] * n,
        "band": [0.3] * n,
        "psi_radius": 0.25 * psi_span,
        "psi_centre_a": float((lo[0] + hi[0]) / 2 * counts[0]) if n >= 1 else 0.0,
        "psi_centre_b": float((lo[1] + hi[1]) / 2 * counts[1]) if n >= 2 else 0.0,
        "psi_inner": 0.2 * psi_span,
        "psi_outer": 0.3 * psi_span,
    }
    table: dict[str, Any] = {"doc": cited(law.summary, robot.cites_thesis), "sample_period": options.sample_period}
    for p in law.parameters:
        value = rule[p.name] if p.name in rule else defaults[p.name]
        table[p.name] = _per_motor(value) if p.per_motor else float(f"{float(value):.6g}")
    if law.zones:
        m = robot.motor_names
        table |= {
            "psi_coordinates": [{m[0]: 1}, {m[1]: 1}],
            "zone_measure": "sliding_variable",
            "psi_placement": "literal",
        }
    return table


def controllers_text(robot: Robot, derived: DerivedModel, options: StarterOptions) -> tuple[str, list[str]]:
    inertia = average_motor_inertia(derived)
    notes = []
    names = []
    for name, law in registry().items():
        if law.feedforward and robot.data.simplified is None:
            continue
        if law.zones and robot.n < 2:
            continue
        names.append(name)
    if robot.data.simplified is None:
        notes.append(
            "only the laws without a model were written: the others use the simplified model, and the "
            "description has no [simplified] section"
        )
    if robot.n < 2:
        notes.append("controller1 and controller2 were left out: their Psi circle needs two motors")
    body = {name: law_table(robot, name, inertia, options) for name in names}
    w, ts = options.bandwidth, options.sample_period
    units = "m, N" if any(robot.prismatic) else "rad, N m"
    head = [
        f"{WRITTEN_BY} for {robot.name} ({robot.source}): controller gains, SI units ({units}).",
        f"# Every law's gains follow its tuning rule at one closed-loop bandwidth w = {w:g} rad/s on this",
        "# robot's average motor inertia M_ii (the diagonal of M(q) over "
        f"{INERTIA_SAMPLES} random states): " + ", ".join(f"{v:.4g}" for v in inertia) + ".",
        "#   pid, pd_gravity:   kp = M w^2, kd = 2 M w, ki = M w^3 / 4",
        "#   computed_torque:   kp = w^2, kd = 2 w, ki = w^3 / 8 (outer loop)",
        "#   sliding laws:      lambda = w, k1 = M w^2, k2 = 2 M w, ki = M w^3 / 4, kr = 2 M w",
        f"# Fixed bounds k are {100 * BOUND_SHARE:g} % of each torque limit, integrator clamps (windup)"
        f" {100 * WINDUP_SHARE:g} %.",
        f"# Sample period {ts:g} s (w Ts = {w * ts:.3g}). `modelgen tune ROBOT --out FILE` searches"
        " better gains from these.",
    ]
    if any(registry()[n].zones for n in names):
        head.append(
            "# The zone laws' Psi circle is drawn on the first two motors' positions in counts, centred at"
            " their mid-range, radius a quarter of the smaller range."
        )
    return "\n".join(head) + "\n\n" + tomli_w.dumps(body), notes


def study_text(robot: Robot, options: StarterOptions, laws: list[str]) -> str:
    runs = [{"controller": "pid"}]
    for name in ("computed_torque", "vsc_integral"):
        if name in laws:
            runs.append({"controller": name, "model": "simplified"})
    body = {
        "tests": ["joint_sweep", *options.trajectories],
        "comparison": {
            "description": "PID beside the model-based laws on the robot's own tests (modelgen init's first study)",
            "runs": runs,
        },
    }
    head = [
        f"{WRITTEN_BY} for {robot.name}: what `modelgen build` simulates and compares.",
        "# joint_sweep moves every joint by a quarter of its range (at most 0.6 rad), out and back.",
    ]
    return "\n".join(head) + "\n\n" + tomli_w.dumps(body)


def plant_text(robot: Robot, options: StarterOptions) -> str:
    limits, speeds = robot.torque_limits, robot.velocity_limits
    realistic = {
        "note": "uncalibrated shares of this robot's limits (modelgen init): calibrate before trusting it",
        "friction": {
            "coulomb": _per_motor(0.02 * limits),
            "viscous": _per_motor(0.05 * limits / speeds),
            "smoothing": 0.01,
        },
        "amplifier": {"bandwidth_hz": 500.0},
        "torque_speed": {"drop_at_velocity_limit": 0.1},
        "delay": {"fraction": 0.5},
        "noise": {"encoder_counts": 0.5},
    }
    head = [
        f"{WRITTEN_BY} for {robot.name}: the plants its controllers are simulated on.",
        "# ideal (built in, not written here): the rigid model. realistic: Coulomb friction 2 % of each torque limit,",
        "# viscous friction 5 % of the limit at the velocity limit, a 500 Hz current loop, 10 % less torque",
        "# at the velocity limit, half a sample of delay and 0.5 counts of encoder noise: guesses, stated.",
    ]
    body = {"study_profile": "realistic", "profiles": {"realistic": realistic}}
    return "\n".join(head) + "\n\n" + tomli_w.dumps(body)


def budgets_text(robot: Robot, files: dict[str, bytes], progress: Callable[[str], None]) -> tuple[str, list[str]]:
    import tempfile

    from modelgen.description.budget_file import generic_target, load_budgets
    from modelgen.verify.budgets import measure, tightened_budgets

    budgets = load_budgets(robot)  # absent: the generic target, nothing gated
    with tempfile.TemporaryDirectory(prefix="modelgen-init-") as tmp:
        package = Path(tmp) / "package"
        package.mkdir()
        for name, blob in files.items():
            (package / name).parent.mkdir(parents=True, exist_ok=True)
            (package / name).write_bytes(blob)
        report = measure(robot, package, budgets, with_ns=False, progress=progress)
    notes = [f"budget measurement: {p} (the limits of what was not measured are left out)" for p in report.problems]
    t = generic_target()
    text = tightened_budgets(report, m4_margin=BUDGET_MARGIN, host_margin=0.2)
    text = text.replace(
        f"# Written by `modelgen budget {robot.name} --write-budgets FILE`", "# Measured by `modelgen init`"
    )
    head = (
        f"{WRITTEN_BY} for {robot.name}, measured on modelgen's generic Cortex-M4F target "
        f"({t.clock_hz / 1e6:g} MHz, {t.flash_wait_states} wait states):\n# put your board's clock and wait "
        "states in [target]; `modelgen budget ROBOT --write-budgets FILE` measures again.\n#\n"
    )
    return head + text, notes


def _kind_path(robot: Robot, kind: str) -> Path:
    _, where = robot.source.companion(kind)
    return Path(str(where))


def _writable(path: Path, force: bool) -> str | None:
    """Why ``path`` is kept (None: it may be written)."""
    if not path.exists() and not path.is_symlink():
        return None
    if not file_written_by_modelgen(path.resolve()):
        return "exists and modelgen did not write it (or it was changed since)"
    if not force:
        return "exists (written by modelgen init; --force replaces it)"
    return None


def init(robot: Robot, options: StarterOptions, progress: Callable[[str], None] = lambda s: None) -> StarterResult:
    """Write the starter data files beside the robot's description (see the module's doc)."""
    if robot.source.builtin is not None:
        raise ModelgenError(f"{robot.name}: a built-in robot has its data files; init takes a description file")
    if not (0 < options.bandwidth * options.sample_period <= 0.2):
        raise ModelgenError(
            f"--bandwidth {options.bandwidth:g} rad/s with a sample period of {options.sample_period:g} s: "
            "w Ts must be in (0, 0.2] for a sampled loop to follow the continuous-time rules"
        )
    try:  # controllers need both: one line now if missing
        _ = robot.counts_per_unit, robot.command_full_scale
    except ModelgenError as exc:
        if robot.source.path is not None and str(robot.source.path).endswith(".urdf"):
            raise ModelgenError(
                f"{exc} (a URDF holds no encoders: `modelgen import-urdf {robot.source.path.name} --out "
                f"{robot.source.path.stem}.toml` writes a description with placeholders to edit, then init that)"
            ) from None
        raise
    result = StarterResult()
    paths = {k: _kind_path(robot, k) for k in ("controllers", "study", "plant", "budgets")}
    todo = {}
    for kind, path in paths.items():
        why = _writable(path, options.force)
        if why is None:
            todo[kind] = path
        else:
            result.kept.append((path, why))
    if not todo:
        return result
    progress("deriving the model")
    derived = DerivedModel(robot)
    texts: dict[str, str] = {}
    progress("writing the controller gains")
    controllers, notes = controllers_text(robot, derived, options)
    result.notes += notes
    laws = list(tomllib.loads(controllers))
    if "controllers" in todo:
        texts["controllers"] = controllers
    if "study" in todo:
        texts["study"] = study_text(robot, options, laws)
    if "plant" in todo:
        texts["plant"] = plant_text(robot, options)
    if "budgets" in todo and options.budgets:
        from modelgen.codegen import package_files
        from modelgen.control import build_controllers
        from modelgen.description.gains import parse_gains

        progress("generating the package to measure")
        gains = parse_gains(controllers, str(paths["controllers"]))
        built = build_controllers(robot, derived.specs, derived.family, gains, derived.model)
        files = package_files(robot, derived.specs, built, gains.source)
        progress("measuring the generated code")
        texts["budgets"], budget_notes = budgets_text(robot, files, progress)
        result.notes += budget_notes
    elif "budgets" in todo:
        result.notes.append("no budget file written (--no-budgets): the generic target applies, nothing gated")
    for kind, text in texts.items():
        write_file_atomically(text, todo[kind])
        result.written.append(todo[kind])
    return result


__all__ = ["StarterOptions", "StarterResult", "WRITTEN_BY", "init", "law_table"]
