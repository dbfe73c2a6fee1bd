"""Robot descriptions and the data files beside them, read and validated into plain typed data.

The first stage of the pipeline: it only reads and checks data and knows nothing of SymPy or
CasADi. A description (``<robot>.toml``) may come with a controller data file
(``.controllers.toml``), a timing-budget file (``.budgets.toml``) and a study file
(``.study.toml``: the robot's tests and the real robot's measurements).
"""

from modelgen.description import overlay as _overlay  # noqa: F401  (registers the overlay format)
from modelgen.description import plant_file as _plant_file  # noqa: F401  (registers the plant file's format)
from modelgen.description.budget_file import MEASURES, Budgets, Target, load_budgets
from modelgen.description.feedforward import Feedforward
from modelgen.description.firmware_target import (
    DEFAULT_TARGET,
    FirmwareTarget,
    default_target,
    firmware_target,
    targets,
)
from modelgen.description.gains import Gains, has_gains, load_gains, parse_gains
from modelgen.description.robot import (
    BUILTIN_ROBOTS,
    Body,
    DescriptionFile,
    Robot,
    RobotSource,
    Transmission,
    load_robot,
    parse_robot,
    plausibility_warnings,
    rotation_matrix,
)
from modelgen.description.study_file import (
    TIME_SCALINGS,
    ComparisonRun,
    ScalingComparison,
    StudyPlan,
    TrajectoryOptions,
    load_study,
    parse_study,
)

__all__ = [
    "DEFAULT_TARGET",
    "FirmwareTarget",
    "default_target",
    "firmware_target",
    "targets",
    "BUILTIN_ROBOTS",
    "TIME_SCALINGS",
    "MEASURES",
    "Body",
    "Budgets",
    "ComparisonRun",
    "DescriptionFile",
    "Feedforward",
    "Gains",
    "Robot",
    "RobotSource",
    "ScalingComparison",
    "StudyPlan",
    "Target",
    "TrajectoryOptions",
    "Transmission",
    "has_gains",
    "load_budgets",
    "load_gains",
    "load_robot",
    "load_study",
    "parse_gains",
    "parse_robot",
    "parse_study",
    "plausibility_warnings",
    "rotation_matrix",
]
