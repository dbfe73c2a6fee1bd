"""C code generation: CasADi functions -> printed C kernels -> firmware package from templates."""

from __future__ import annotations

from pathlib import Path

from ..description import Robot
from ..dynamics import derive
from ..functions import build_model_functions
from ..simplified import fit_family
from .package import PackageConfig, render_package, write_tree_atomically

PRECISIONS = {"double": ("double",), "float": ("float",), "both": ("double", "float")}


def build_all_controllers(robot: Robot, specs, family, gains_path=None):
    """Every controller of the robot's data file, with each feedforward model where it has one."""
    from ..controllers import CONTROLLERS, MODEL_BASED, build_controller, load_gains

    if gains_path is None and not robot.source.startswith("<built-in"):
        return None, []  # a user's description without a controller data file: model only
    source, data = load_gains(robot, gains_path)
    out = []
    for name in CONTROLLERS:
        if name not in data:
            continue
        for model in (("simplified", "full") if name in MODEL_BASED else ("simplified",)):
            out.append(build_controller(robot, name, specs, family, model=model, gains_path=gains_path))
    return source, out


def model_package_files(robot: Robot, precision: str = "both", gains_path=None) -> dict[str, bytes]:
    """Derive, build the CasADi functions and render every file of the robot's firmware package."""
    import json

    from .package import render_controllers

    model = derive(robot)
    family = fit_family(model)
    specs = build_model_functions(model, family)
    config = PackageConfig(PRECISIONS[precision])
    source, controllers = build_all_controllers(robot, specs, family, gains_path)
    files = render_package(robot, specs, config, with_controllers=bool(controllers))
    if controllers:
        ctl_files, ctl_manifest = render_controllers(robot, controllers, source, config)
        files.update(ctl_files)
        manifest = json.loads(files["manifest.json"])
        manifest["controllers"] = ctl_manifest
        files["manifest.json"] = (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode()
    return files


def generate(robot: Robot, out_dir: Path | None = None, precision: str = "both") -> Path:
    out = Path(out_dir) if out_dir is not None else Path("generated") / robot.name
    files = model_package_files(robot, precision)
    write_tree_atomically(files, out)
    return out
