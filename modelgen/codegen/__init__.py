"""C code generation: CasADi functions -> printed C kernels -> firmware package from templates."""

from __future__ import annotations

import json
from pathlib import Path

from modelgen.codegen.package import (
    PackageConfig,
    firmware_example,
    format_calls,
    render_controllers,
    render_firmware,
    render_model_package,
    robot_subject,
)
from modelgen.control import Controller
from modelgen.description import DEFAULT_TARGET, Robot
from modelgen.description.citations import without_citations
from modelgen.fileio import PACKAGE_PRODUCTS, write_tree_atomically
from modelgen.model.spec import FunctionSpec

PRECISIONS = {"double": ("double",), "float": ("float",), "both": ("double", "float")}


def _controllers_readme(robot: Robot, entries: list[dict]) -> str:
    p = robot.name
    example = entries[0]["name"]  # a step this package has (the README names only what exists)
    lines = [
        "",
        "## Controllers",
        "",
        f"`{p}_controllers.h` declares, per controller, a parameter struct, a state struct and",
        "`_init` (the data file's gains, prepared), `_prepare` (checks every parameter is finite and",
        "computes what the step needs of the gains alone: call it after changing one), `_check`",
        "(finite and prepared?), `_reset` and `_step`; `_f32` twins compute in float:",
        "",
        "```c",
        f"{example}_params par;",
        f"{example}_state st;",
        f"{example}_init(&par);",
        f"{example}_reset(&st);",
        "/* every sample period: measured q (rad), qd (rad/s), demand q_d, qd_d, qdd_d */",
        f"if ({example}_step(&par, &st, q, qd, q_d, qd_d, qdd_d, tau) == {p.upper()}_OK)",
        f"    {p}_torque_to_command(tau, command);   /* +/- {robot.command_full_scale} drive commands; 0 = OK */",
        "```",
        "",
        "| controller | computes | sample period | cost of `_step` |",
        "|---|---|---|---|",
    ]
    for e in entries:
        ops = e["operations"]
        tr = format_calls(ops["transcendental"], empty="")
        other = sum(ops["other"].values())
        cost = (
            f"{ops['arithmetic']} arithmetic"
            + (f", {tr}" if tr else "")
            + (f", {other} compare/select" if other else "")
        )
        lines.append(f"| `{e['name']}` | {e['doc']} | {e['sample_period_s'] * 1000:g} ms | {cost} |")
    return "\n".join(lines) + "\n"


def package_files(
    robot: Robot,
    specs: list[FunctionSpec],
    controllers: list[Controller] | None = None,
    gains_source: str | None = None,
    precision: str = "both",
    trig: str = "kernel",
    target: str = DEFAULT_TARGET,
) -> dict[str, bytes]:
    """Every file of the robot's firmware package, in memory (name -> bytes): the model functions
    ``specs`` and the ``controllers`` (built from the data file ``gains_source``) printed to C; the
    sin and cos of both builds by the bounded-range kernels or (``trig="libm"``) libm's; the firmware
    example and the build files' cross flags for the firmware ``target``."""
    config = PackageConfig(PRECISIONS[precision], trig, target)
    firmware = firmware_example(robot, controllers or [], config)
    subject = robot_subject(robot, next((s.route for s in specs if s.name == "inverse_dynamics"), ""))
    files = render_model_package(subject, specs, config, with_controllers=bool(controllers), firmware=firmware)
    if firmware:
        files.update(render_firmware(subject, firmware, config))
    if controllers:
        ctl_files, ctl_manifest = render_controllers(robot, controllers, gains_source or "(not stated)", config)
        files.update(ctl_files)
        manifest = json.loads(files["manifest.json"])
        manifest["controllers"] = ctl_manifest
        manifest["status_codes"]["ERR_STALE_PARAMETERS"] = 3  # _check of a changed, unprepared struct
        files["manifest.json"] = (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode()
        files["README.md"] += _controllers_readme(robot, ctl_manifest).encode()
    return files if robot.cites_thesis else uncited_files(files)


def uncited_files(files: dict[str, bytes]) -> dict[str, bytes]:
    """A package's files with the thesis's citations taken out of every text (its comments, docs
    and manifest: no C token has the form of a citation)."""
    out = {}
    for name, blob in files.items():
        try:
            out[name] = without_citations(blob.decode("utf-8")).encode()
        except UnicodeDecodeError:
            out[name] = blob
    return out


def write_package(files: dict[str, bytes], out_dir: Path) -> Path:
    out = Path(out_dir)
    write_tree_atomically(files, out, products=PACKAGE_PRODUCTS)  # what its Makefile makes in place goes with it
    return out
