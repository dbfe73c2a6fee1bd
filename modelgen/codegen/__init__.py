"""C code generation: CasADi functions -> printed C kernels -> firmware package from templates."""

from __future__ import annotations

from pathlib import Path

from ..description import Robot
from ..dynamics import derive
from ..functions import build_model_functions
from ..simplified import fit_family
from .package import PackageConfig, render_package, write_tree_atomically

PRECISIONS = {"double": ("double",), "float": ("float",), "both": ("double", "float")}


def model_package_files(robot: Robot, precision: str = "both") -> dict[str, bytes]:
    """Derive, build the CasADi functions and render every file of the robot's model package."""
    model = derive(robot)
    family = fit_family(model)
    specs = build_model_functions(model, family)
    return render_package(robot, specs, PackageConfig(PRECISIONS[precision]))


def generate(robot: Robot, out_dir: Path | None = None, precision: str = "both") -> Path:
    out = Path(out_dir) if out_dir is not None else Path("generated") / robot.name
    files = model_package_files(robot, precision)
    write_tree_atomically(files, out)
    return out
