"""Stored study results: what `modelgen fairtune`, `montecarlo`, `sensitivity`, `vibration`, `uncertainty` and
`pil` write, and
what the report reads back.

Each is one JSON record naming its kind, the description (by hash) and the plant profile it ran on,
so that the report never shows a study of another description as this one's. The studies take
minutes to hours; the report only reads their records (it never re-runs one), from the folder
the commands write to by default (``build/ROBOT/studies``) or one given with ``--studies``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError, model_validator

from modelgen.errors import ModelgenError

KINDS = ("fairtune", "montecarlo", "sensitivity", "vibration", "uncertainty", "pil")


class _Fields(BaseModel):
    # a record carries more than the report reads (tables, samples): those are kept, not checked
    model_config = ConfigDict(extra="allow")


class ErrorsPerTest(_Fields):
    max: list[float]


class FairtuneRow(_Fields):
    controller: str
    model: str
    candidates: int
    omega: float | None
    second_axis: list[str] = []
    factor: float | None = None
    J: float | None = None
    feasible_candidates: int = 0
    tests: dict[str, ErrorsPerTest] | None = None

    @model_validator(mode="after")
    def _best_is_whole(self) -> FairtuneRow:
        if self.omega is not None and (self.factor is None or self.J is None or self.tests is None):
            raise ValueError("a row with a best candidate needs its factor, J and tests")
        return self


class Candidate(_Fields):
    omega: float
    factor: float
    J: float
    chatter_ratio: float
    error_max: float


class RankedLaw(_Fields):
    controller: str
    model: str
    candidate: Candidate | None


class Ranking(_Fields):
    factor: float | None  # of the chattering limit; None: no limit
    limit: float | None
    ranking: list[RankedLaw]


class ExcludedCandidate(Candidate):
    controller: str
    model: str


class FairtuneBody(_Fields):
    tests: list[str]
    rows: list[FairtuneRow]
    # recorded since issue 23 (an older record has none: the report says so)
    chatter_limit: float | None = None
    chatter_basis: str = ""
    rankings: list[Ranking] = []
    excluded_by_limit: list[ExcludedCandidate] = []


class MonteCarloDraws(_Fields):
    runs: int
    seed: int
    inertia_spread: float
    payload_kg: float
    friction_spread: float
    cog_spread_m: float = 0.0
    error_bound_counts: float


class MonteCarloRow(_Fields):
    test: str
    controller: str
    model: str
    runs: int
    max_percentiles: dict[str, list[float]]
    integral_percentiles: dict[str, list[float]]
    max_samples: list[list[float]]
    at_torque_limit_pct: float
    saturated_samples_pct_median: float
    beyond_error_bound_pct: float

    @model_validator(mode="after")
    def _median_and_95th(self) -> MonteCarloRow:
        for name in ("max_percentiles", "integral_percentiles"):
            if not {"50", "95"} <= set(getattr(self, name)):
                raise ValueError(f"{name} needs the 50th and 95th percentiles")
        return self


class MonteCarloBody(_Fields):
    draws: MonteCarloDraws
    rows: list[MonteCarloRow]


class SensitivityTest(_Fields):
    integral_sum: float
    max: float


class SensitivityRow(_Fields):
    parameter: str
    factor: float
    tests: dict[str, SensitivityTest] = {}
    skipped: str | None = None  # why a scaled value was not run (outside its range)

    @model_validator(mode="after")
    def _run_or_skipped(self) -> SensitivityRow:
        if bool(self.tests) == (self.skipped is not None):
            raise ValueError("a row has either its tests or why it was skipped")
        return self


class SensitivityBody(_Fields):
    controller: str
    factors: list[float]
    rows: list[SensitivityRow]


class PilRow(_Fields):
    test: str
    controller: str
    model: str
    c_name: str
    samples: int
    min: int
    mean: float
    max: int


class PilBody(_Fields):
    rows: list[PilRow]


class VibrationPoint(_Fields):
    frequency_hz: float
    fitted_cost: float
    ratio: dict[str, float]


class VibrationFit(_Fields):
    frequencies_hz: list[float]
    damping_ratios: list[float]
    cost: float
    cost_without_modes: float
    improvement: float
    improvement_se: float
    decided_by_the_data: bool
    converged: bool | None
    evaluations: int


class VibrationBody(_Fields):
    fit: VibrationFit
    sweep_motor: int
    ratio_of: list[str]
    measured_ratio: dict[str, float]
    verdict: str
    summary: list[str]
    rows: list[VibrationPoint]  # the sweep


class ParameterRow(_Fields):
    label: str
    value: float
    low: float
    high: float
    determined: bool


class UncertaintyFit(_Fields):
    parameters: list[ParameterRow]
    residual_sd: float
    numbers: int


class PredictionRow(_Fields):
    label: str
    value: float
    low: float
    high: float


class OrderingRow(_Fields):
    label: str
    thesis_below: bool
    predicted_below: bool
    kept: bool
    decided: bool


class UncertaintyBody(_Fields):
    method: str
    footing: str
    fit: UncertaintyFit
    rows: list[PredictionRow]  # every predicted entry's interval
    orderings: list[OrderingRow]
    evaluations: int
    controllers: list[str]


# what the report reads of each kind's record, checked when it is read (so a section never meets a
# missing or mistyped field: the report catches no error of its own)
BODIES: dict[str, type[_Fields]] = {
    "fairtune": FairtuneBody,
    "montecarlo": MonteCarloBody,
    "sensitivity": SensitivityBody,
    "vibration": VibrationBody,
    "uncertainty": UncertaintyBody,
    "pil": PilBody,
}
FORMAT = 1


STUDIES_FOLDER = "studies"  # inside the build folder: a build carries it over


def default_folder(robot_name: str) -> Path:
    return Path("build") / robot_name / STUDIES_FOLDER


def record(kind: str, study: Any, plant: str, body: dict[str, Any]) -> dict[str, Any]:
    """A study's result as stored: its kind, the description and plant it ran on, what its runs'
    gains were (the footing, the shared bandwidth, the time scaling on that plant), and ``body``."""
    assert kind in KINDS, kind
    profile = study.plant_file.profile(plant) if plant in study.plant_file.profiles else None
    return {
        "format": FORMAT,
        "kind": kind,
        "robot": study.robot.name,
        "description_hash": study.robot.hash,
        "plant": plant,
        "runs": {
            "footing": study.applied_footing(profile),
            "shared_bandwidth_rad_s": study.study_plan.experiment.bandwidth,
            "time_scaling": study.experiment_scaling(profile) or study.study_plan.trajectory.time_scaling,
            "gains": study.default_gains.source,
        },
        "engine": study.engine.value,  # the study's runs' (a batch study's body states its own)
        **body,
    }


def write_record(rec: dict[str, Any], path: Path | str | None = None) -> Path:
    """Store ``rec`` at ``path`` (default: its kind's file in :func:`default_folder`), replacing only a
    file modelgen wrote there and nobody changed since (:func:`modelgen.fileio.write_file_atomically`)."""
    from modelgen.fileio import write_file_atomically

    path = Path(path) if path is not None else default_folder(rec["robot"]) / f"{rec['kind']}.json"
    write_file_atomically(json.dumps(rec, indent=2) + "\n", path)
    return path


def _check(path: Path, raw: Any, kind: str) -> dict[str, Any]:
    """The record's own fields, checked; the report reads the rest and turns a missing or mistyped
    one into a one-line error naming the file."""
    if not isinstance(raw, dict):
        raise ModelgenError(f"{path}: (file): must be a JSON object (a modelgen {kind} record)")
    if raw.get("format") != FORMAT:
        raise ModelgenError(f"{path}: format: must be {FORMAT} (got {raw.get('format')!r}); re-run modelgen {kind}")
    if raw.get("kind") != kind:
        raise ModelgenError(f"{path}: kind: must be {kind!r} (got {raw.get('kind')!r})")
    for name in ("robot", "description_hash", "plant"):
        if not isinstance(raw.get(name), str):
            raise ModelgenError(f"{path}: {name}: must be a string")
    if not isinstance(raw.get("rows"), list):
        raise ModelgenError(f"{path}: rows: must be a list")
    try:
        BODIES[kind].model_validate(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(x) for x in err["loc"]) or "(record)"
        raise ModelgenError(f"{path}: {where}: {err['msg']}; re-run modelgen {kind}") from None
    return raw


def read_records(folder: Path, description_hash: str) -> tuple[dict[str, dict[str, Any]], list[str]]:
    """The records in ``folder`` of this description, by kind, and a note for each one left out (of
    another description). A missing folder or file is no record; a malformed one is an error."""
    found: dict[str, dict[str, Any]] = {}
    notes: list[str] = []
    for kind in KINDS:
        path = folder / f"{kind}.json"
        if not path.is_file():
            continue
        try:
            raw = json.loads(path.read_bytes())
        except (OSError, ValueError) as exc:
            raise ModelgenError(f"{path}: (file): is not readable JSON: {exc}") from None
        rec = _check(path, raw, kind)
        if rec["description_hash"] != description_hash:
            notes.append(f"{path}: left out: it ran on another description (sha256 {rec['description_hash'][:12]})")
            continue
        rec["path"] = str(path)
        found[kind] = rec
    return found, notes


__all__ = ["KINDS", "default_folder", "read_records", "record", "write_record"]
