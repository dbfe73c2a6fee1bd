"""C code generation: CasADi functions -> printed C kernels -> firmware package from templates."""

from __future__ import annotations

from pathlib import Path

from ..description import Robot
from ..dynamics import derive
from ..functions import build_model_functions
from ..simplified import fit_family
from .package import PackageConfig, render_package, write_tree_atomically

PRECISIONS = {"double": ("double",), "float": ("float",), "both": ("double", "float")}


def build_all_controllers(robot: Robot, specs, family, gains_path=None, model_obj=None):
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
            out.append(build_controller(robot, name, specs, family, model=model, gains_path=gains_path,
                                        symbolic_model=model_obj))
    return source, out


def _controllers_readme(robot: Robot, entries: list[dict]) -> str:
    p = robot.name
    lines = ["", "## Controllers", "",
             f"`{p}_controllers.h` declares, per controller, a parameter struct, a state struct and",
             "`_init` (the data file's gains), `_check` (every parameter finite: call it after changing one),",
             "`_reset` and `_step`; `_f32` twins compute in float:", "",
             "```c",
             f"{p}_controller2_simplified_params par;",
             f"{p}_controller2_simplified_state st;",
             f"{p}_controller2_simplified_init(&par);",
             f"{p}_controller2_simplified_reset(&st);",
             "/* every sample period: measured q (rad), qd (rad/s), demand q_d, qd_d, qdd_d */",
             f"if ({p}_controller2_simplified_step(&par, &st, q, qd, q_d, qd_d, qdd_d, tau) == {p.upper()}_OK)",
             f"    {p}_torque_to_command(tau, command);   /* +/- {robot.data.robot.command_full_scale} drive commands */",
             "```", "",
             "| controller | computes | sample period | cost of `_step` |", "|---|---|---|---|"]
    for e in entries:
        ops = e["operations"]
        tr = ", ".join(f"{v} {k}" for k, v in sorted(ops["transcendental"].items()))
        other = sum(ops["other"].values())
        cost = f"{ops['arithmetic']} arithmetic" + (f", {tr}" if tr else "") + (f", {other} compare/select" if other else "")
        lines.append(f"| `{e['name']}` | {e['doc']} | {e['sample_period_s'] * 1000:g} ms | {cost} |")
    return "\n".join(lines) + "\n"


def model_package_files(robot: Robot, precision: str = "both", gains_path=None, model=None, family=None, specs=None,
                        controllers=None) -> dict[str, bytes]:
    """Derive, build the CasADi functions and render every file of the robot's firmware package.

    ``model``, ``family``, ``specs`` and ``controllers`` (gains source, controller list) may be
    given when an earlier stage has built them already."""
    import json

    from .package import render_controllers

    model = model or derive(robot)
    family = family or fit_family(model)
    specs = specs or build_model_functions(model, family)
    config = PackageConfig(PRECISIONS[precision])
    source, controllers = controllers or build_all_controllers(robot, specs, family, gains_path, model)
    files = render_package(robot, specs, config, with_controllers=bool(controllers))
    if controllers:
        ctl_files, ctl_manifest = render_controllers(robot, controllers, source, config)
        files.update(ctl_files)
        manifest = json.loads(files["manifest.json"])
        manifest["controllers"] = ctl_manifest
        files["manifest.json"] = (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode()
        files["README.md"] += _controllers_readme(robot, ctl_manifest).encode()
    return files


def generate(robot: Robot, out_dir: Path | None = None, precision: str = "both") -> Path:
    out = Path(out_dir) if out_dir is not None else Path("generated") / robot.name
    files = model_package_files(robot, precision)
    write_tree_atomically(files, out)
    return out
