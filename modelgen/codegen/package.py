"""Render a firmware package (header, double and float sources, build files, README, manifest, bench).

Stages, acados-style: the CasADi function specs come in (``functions``), the printer turns each
into C per target (``printer``), the Jinja templates in ``templates/c`` wrap them into the API,
and :func:`modelgen.fileio.write_tree_atomically` puts the folder in place once every file is rendered.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import casadi
import numpy as np
import sympy

from modelgen import __version__
from modelgen.codegen.board import linker_script, linker_script_name, startup_source
from modelgen.codegen.printer import (
    LIBM_TARGETS,
    TARGETS,
    TRIG_ABS_ERROR_F32,
    TRIG_ABS_ERROR_F64,
    TRIG_RANGE_F32,
    TRIG_RANGE_F64,
    CTarget,
    parameter_hoisting,
    print_function,
    print_preparation,
)
from modelgen.control import Controller
from modelgen.description import DEFAULT_TARGET, FirmwareTarget, Robot, firmware_target
from modelgen.description.urdf import Chain, c_identifier
from modelgen.model.ops import OpCount, format_calls
from modelgen.model.rnea import ROUTE
from modelgen.model.spec import FunctionSpec
from modelgen.model.transmission import Transmissions
from modelgen.templates import environment


def _environment():
    """The C templates, with the trig kernels' stated ranges and error bounds."""
    env = environment("c")
    env.globals.update(
        trig_range=repr(TRIG_RANGE_F32),
        trig_error=f"{TRIG_ABS_ERROR_F32:g}",
        trig_range_f64=repr(TRIG_RANGE_F64),
        trig_error_f64=f"{TRIG_ABS_ERROR_F64:g}",
    )
    return env


@dataclass(frozen=True)
class PackageConfig:
    """What to generate for one robot."""

    precisions: tuple[str, ...] = ("double", "float")
    trig: str = "kernel"  # sin and cos of both builds: "kernel" (bounded range) or "libm"
    firmware_target: str = DEFAULT_TARGET  # the processor the firmware example and its build files are for

    def targets(self) -> list[CTarget]:
        return [(LIBM_TARGETS if self.trig == "libm" else TARGETS)[p] for p in self.precisions]


@dataclass
class RenderedFunction:
    name: str
    c_name: str
    doc: str
    inputs: list
    outputs: list
    params: dict[str, str]
    kernel_signature: dict[str, str]
    body: dict[str, str]
    kernel_call: str
    op_count: OpCount
    stack_double: int
    stack_float: int
    bench_args_double: str
    bench_args_float: str
    has_float: bool
    route: str

    @property
    def ops(self) -> str:
        return self.op_count.summary()

    @property
    def transcendental_text(self) -> str:
        t = self.op_count.transcendental
        return format_calls(t)


def robot_argument(robot: Robot) -> str:
    """How the README and header tell a user to regenerate (no absolute paths: byte-identical)."""
    return robot.source.argument


def _render_function(spec: FunctionSpec, prefix: str, targets: list[CTarget]) -> RenderedFunction:
    f = spec.function
    arg_names = [p.name for p in spec.inputs]
    res_names = [f"res_{p.name}" for p in spec.outputs]
    params, ksig, body = {}, {}, {}
    ops = None
    for t in targets:
        printed = print_function(f, f"kernel_{spec.name}", t, arg_names, res_names)
        ops = printed.ops
        ksig[t.precision] = printed.signature
        body[t.precision] = "\n".join(printed.body)
        ps = [f"const {t.real} {p.name}[{p.size}]" for p in spec.inputs]
        ps += [f"{t.real} {p.name}[{p.size}]" for p in spec.outputs]
        params[t.precision] = ", ".join(ps)
    n_locals = f.sz_w() + sum(p.size for p in spec.outputs)
    bench_in_d = [f"in_d[{min(i, 2)}]" for i in range(len(spec.inputs))]
    bench_in_f = [f"in_f[{min(i, 2)}]" for i in range(len(spec.inputs))]
    outs_d = ["out_d", "out_d2"][: len(spec.outputs)]
    outs_f = ["out_f", "out_f2"][: len(spec.outputs)]
    assert ops is not None, "a package has at least one target"
    return RenderedFunction(
        name=spec.name,
        c_name=f"{prefix}_{spec.name}",
        doc=spec.doc,
        inputs=spec.inputs,
        outputs=spec.outputs,
        params=params,
        kernel_signature=ksig,
        body=body,
        kernel_call=", ".join(arg_names + [f"r_{p.name}" for p in spec.outputs]),
        op_count=ops,
        stack_double=8 * n_locals,
        stack_float=4 * n_locals,
        bench_args_double=", ".join(bench_in_d + outs_d),
        bench_args_float=", ".join(bench_in_f + outs_f),
        has_float=any(t.precision == "float" for t in targets),
        route=spec.route,
    )


def bench_state(robot: Robot) -> tuple[list[str], list[str], list[str]]:
    """Mid-range joint angles mapped to motor angles, moderate rates: the bench's input."""
    theta = robot.joint_ranges.mean(axis=1)
    q = Transmissions(robot).motor_angles(theta)
    n = robot.n
    return ([repr(float(x)) for x in q], [repr(0.5)] * n, [repr(1.0)] * n)


def _header_context(robot: Robot) -> dict[str, Any]:
    """What every generated file's header says of its robot and generator (model and controller files)."""
    return dict(
        prefix=robot.name,
        PREFIX=robot.name.upper(),
        title=robot.data.robot.title or robot.name,
        n=robot.n,
        modelgen_version=__version__,
        casadi_version=casadi.__version__,  # type: ignore[attr-defined]
        description_hash=robot.hash,
    )


@dataclass(frozen=True)
class PackageSubject:
    """What a model package's files say of what it models: a description's robot (motor
    coordinates through its transmissions) or a URDF chain (joint coordinates)."""

    prefix: str  # a C identifier
    title: str
    n: int
    description_hash: str
    source: str
    regenerate: str  # the command that regenerates the package
    variants: dict[str, Any]
    coordinates: str  # "the motor shaft angles (...)"
    readme_coordinates: str
    joint_note: str
    motors: list[dict[str, str]]  # name (a C identifier), limit, unit
    counts_per_rev: int | None
    command_full_scale: int | None
    bench: tuple[list[str], list[str], list[str]]
    units: dict[str, str]
    route: str  # which derivation produced the functions


def robot_subject(robot: Robot, route: str) -> PackageSubject:
    motor_list = ", ".join(robot.motor_names)
    return PackageSubject(
        prefix=robot.name,
        title=robot.data.robot.title or robot.name,
        n=robot.n,
        description_hash=robot.hash,
        source=robot_argument(robot) if robot_argument(robot) != robot.name else f"built-in robot '{robot.name}'",
        regenerate=f"modelgen generate {robot_argument(robot)}",
        variants=robot.data.variants.model_dump(),
        coordinates=f"the motor shaft angles ({motor_list})",
        readme_coordinates=f"motor shaft coordinates {motor_list}",
        joint_note="Joint angles: "
        + ", ".join(robot.joint_names)
        + "."
        + (
            " Prismatic joints ("
            + ", ".join(j for j, p in zip(robot.joint_names, robot.prismatic) if p)
            + ") are positions in m; a motor driving one directly is in m, m/s and N."
            if any(robot.prismatic)
            else ""
        ),
        motors=[
            {
                "name": m.name,
                "limit": repr(float(m.torque_limit)),
                "unit": robot.motor_units(i).torque,
                "description": m.description,
            }
            for i, m in enumerate(robot.data.motors)
        ],
        counts_per_rev=robot.data.robot.encoder_counts_per_rev,
        command_full_scale=robot.data.robot.command_full_scale,
        bench=bench_state(robot),
        units={"angle": "rad", "velocity": "rad/s", "acceleration": "rad/s^2", "torque": "N m"},
        route=route,
    )


def chain_subject(chain: Chain, regenerate: str, prefix: str | None = None) -> PackageSubject:
    """A URDF chain's package: joint coordinates, the joints' effort limits as the torque limits."""
    names: list[str] = []
    for j in chain.joints:
        name = c_identifier(j.name, "joint")
        names.append(name if name not in names else f"{name}_{len(names)}")
    kinds = {j.kind for j in chain.joints}
    motors = [
        {"name": nm, "limit": repr(float(j.effort)), "unit": "N m" if j.kind == "revolute" else "N"}
        for nm, j in zip(names, chain.joints)
        if j.effort is not None
    ]
    mid = [0.5 * (j.lower + j.upper) if j.lower is not None and j.upper is not None else 0.3 for j in chain.joints]
    return PackageSubject(
        prefix=prefix or c_identifier(chain.name),
        title=f"{chain.name} chain {chain.base} to {chain.tip} (URDF)",
        n=chain.n,
        description_hash=chain.hash,
        source=chain.source,
        regenerate=regenerate,
        variants={},
        coordinates=f"the joint positions ({', '.join(chain.joint_names)})",
        readme_coordinates=f"joint coordinates {', '.join(chain.joint_names)}",
        joint_note=("Prismatic joints are in m, m/s, m/s^2 and N. " if "prismatic" in kinds else "")
        + f"Route: {ROUTE}.",
        motors=motors,
        counts_per_rev=None,
        command_full_scale=None,
        bench=([repr(float(x)) for x in mid], [repr(0.5)] * chain.n, [repr(1.0)] * chain.n),
        units={
            "angle": "rad (m for prismatic joints)",
            "velocity": "rad/s",
            "acceleration": "rad/s^2",
            "torque": "N m",
        },
        route=ROUTE,
    )


def firmware_example(robot: Robot, controllers: list[Controller], config: PackageConfig) -> dict[str, Any] | None:
    """What the package's bare-metal example runs: every float32 controller step with its sample
    period, by default the first zone controller with the simplified model (else the first)."""
    if not controllers or "float" not in config.precisions:
        return None
    default = next((c for c in controllers if c.spec.zones and c.model == "simplified"), controllers[0])
    return {
        "default": f"{robot.name}_{default.c_name}",
        "controllers": [
            {"c_name": f"{robot.name}_{c.c_name}", "period_us": int(round(c.sample_period * 1e6))} for c in controllers
        ],
        "sources": [f"{robot.name}_f32.c", f"{robot.name}_controllers_f32.c"],
    }


def firmware_build(target: FirmwareTarget) -> dict[str, Any]:
    """What the package's build files and firmware example say of the firmware target."""
    t = target.table
    return {
        "name": target.name,
        "processor": t.processor,
        # the C library's flags with the processor's (picolibc's specs on RISC-V; none on Arm)
        "arch": " ".join(target.processor_flags),
        "linker_script": linker_script_name(target),
        "compiler": t.compiler,
        "link": " ".join(target.link_flags),
        "riscv": target.is_riscv,
        # what paces the samples: SysTick counts the core clock; RISC-V's machine timer its own rate
        "clock_macro": "TIMER_HZ" if target.is_riscv else "CORE_HZ",
        "core_hz": t.emulator.timer_hz if target.is_riscv else t.clock_hz,
    }


def render_firmware(sub: PackageSubject, firmware: dict[str, Any], config: PackageConfig) -> dict[str, bytes]:
    """The firmware example's files (firmware/...) of the package of ``sub``, for the config's target."""
    target = firmware_target(config.firmware_target)
    env = _environment()
    ctx = dict(
        board=firmware_build(target),
        prefix=sub.prefix,
        PREFIX=sub.prefix.upper(),
        title=sub.title,
        modelgen_version=__version__,
        command_full_scale=sub.command_full_scale,
        controllers=firmware["controllers"],
        default_controller=firmware["default"],
    )
    return {
        "firmware/main.c": env.get_template("firmware_main.c.j2").render(ctx).encode(),
        # the start-up code and memory map the budget and PIL harnesses link, shipped as they are
        "firmware/startup.c": startup_source(target).encode(),
        f"firmware/{linker_script_name(target)}": linker_script(target).encode(),
    }


def render_model_package(
    subject: PackageSubject,
    specs: list[FunctionSpec],
    config: PackageConfig,
    with_controllers: bool = False,
    generator: dict[str, str] | None = None,
    firmware: dict[str, Any] | None = None,
) -> dict[str, bytes]:
    """All files of a model package, in memory (name -> bytes)."""
    env = _environment()
    prefix = subject.prefix
    targets = config.targets()
    functions = [_render_function(s, prefix, targets) for s in specs]
    variants = ", ".join(f"{k}={v}" for k, v in subject.variants.items()) or "none"
    sources = [(f"{prefix}{t.suffix}.c", f"{prefix}{t.suffix}.o") for t in targets]
    if with_controllers:
        sources += [(f"{prefix}_controllers{t.suffix}.c", f"{prefix}_controllers{t.suffix}.o") for t in targets]
    bq, bqd, bqdd = subject.bench
    ctx = dict(
        prefix=prefix,
        PREFIX=prefix.upper(),
        title=subject.title,
        n=subject.n,
        modelgen_version=__version__,
        casadi_version=casadi.__version__,  # type: ignore[attr-defined]
        description_hash=subject.description_hash,
        sympy_version=sympy.__version__,
        source=subject.source,
        regenerate=subject.regenerate,
        variants=variants,
        coordinates=subject.coordinates,
        readme_coordinates=subject.readme_coordinates,
        joint_note=subject.joint_note,
        motors=subject.motors,
        counts_per_rev=subject.counts_per_rev,
        command_full_scale=subject.command_full_scale,
        functions=functions,
        targets=targets,
        sources=sources,
        objects=[o for _, o in sources],
        sources_only=[s for s, _ in sources],
        bench_q=bq,
        bench_qd=bqd,
        bench_qdd=bqdd,
        max_out=max(p.size for f in functions for p in f.outputs),
        libm_double="sin, cos, sqrt, atan2",
        libm_float="sinf, cosf, sqrtf, atan2f",
        trig_float_kernel=any(t.trig_kernel and t.precision == "float" for t in targets),
        trig_double_kernel=any(t.trig_kernel and t.precision == "double" for t in targets),
        firmware=firmware,
        board=firmware_build(firmware_target(config.firmware_target)),
    )
    files = {f"{prefix}.h": env.get_template("robot.h.j2").render(ctx)}
    if ctx["trig_float_kernel"]:
        files[f"{prefix}_trig_f32.h"] = env.get_template("trig_f32.h.j2").render(ctx)
    if ctx["trig_double_kernel"]:
        files[f"{prefix}_trig_f64.h"] = env.get_template("trig_f64.h.j2").render(ctx)
    for t in targets:
        files[f"{prefix}{t.suffix}.c"] = env.get_template("robot.c.j2").render(ctx, target=t)
    if "double" in config.precisions:
        files["bench_main.c"] = env.get_template("bench_main.c.j2").render(ctx)
    files["Makefile"] = env.get_template("Makefile.j2").render(ctx)
    files["CMakeLists.txt"] = env.get_template("CMakeLists.txt.j2").render(ctx)
    files["README.md"] = env.get_template("README.md.j2").render(ctx)
    manifest = {
        "robot": prefix,
        "description_sha256": subject.description_hash,
        "source": ctx["source"],
        "variants": subject.variants,
        "generator": generator
        or {
            "modelgen": __version__,
            "casadi": casadi.__version__,  # type: ignore[attr-defined]
            "sympy": sympy.__version__,
            "numpy": np.__version__.split(".")[0] + ".x",
        },
        "precisions": list(config.precisions),
        "route": subject.route,
        "units": subject.units,
        "status_codes": {"OK": 0, "ERR_NONFINITE_INPUT": 1, "ERR_NONFINITE_RESULT": 2},
        # each motor's C name, torque limit and what it drives (an imported URDF's joint, by its own name)
        "motors": subject.motors,
        "functions": [
            {
                "name": f.c_name,
                "doc": f.doc,
                "signatures": {t.precision: f"int {f.c_name}{t.suffix}({f.params[t.precision]})" for t in targets},
                "inputs": [{"name": p.name, "size": p.size, "unit": p.unit} for p in f.inputs],
                "outputs": [{"name": p.name, "size": p.size, "unit": p.unit} for p in f.outputs],
                "operations": f.op_count.as_dict(),
                **({"route": f.route} if f.route else {}),
                "stack_bytes": {"double": f.stack_double, "float": f.stack_float},
            }
            for f in functions
        ],
    }
    files["manifest.json"] = json.dumps(manifest, indent=2, sort_keys=True) + "\n"
    return {k: v.encode("utf-8") for k, v in files.items()}


@dataclass
class RenderedController:
    name: str
    c_name: str
    doc: str
    sample_period: str
    fields: list[dict]
    n_params: int
    n_state_c: int
    kernel_signature: dict[str, str]
    body: dict[str, str]
    op_count: OpCount
    state_init: list[float]
    state_doc: str
    n_derived: int  # values of the gains alone the step reads (written by _prepare)
    prepare_body: dict[str, str]
    prepare_count: OpCount | None

    @property
    def ops(self) -> str:
        return self.op_count.summary()

    @property
    def prepare_ops(self) -> str:
        return self.prepare_count.summary() if self.prepare_count else "nothing"


def parameter_struct_size(ctl: Controller) -> int:
    """How many reals the controller's parameter struct holds: its fields (the parameter vector, in
    order), then the values ``_prepare`` derives from them (its ``derived`` array)."""
    return len(np.asarray(ctl.parameters).ravel()) + len(parameter_hoisting(ctl.step, ctl.step.index_in("p")).derived)


def render_controller(ctl: Controller, prefix: str, targets: list[CTarget], n: int) -> RenderedController:
    law = ctl.spec
    name = ctl.c_name
    f = ctl.step
    args = [f.name_in(j) for j in range(f.n_in())]
    res = [f"res_{f.name_out(j)}" for j in range(f.n_out())]
    fields: list[dict[str, Any]] = []
    offset = 0
    for key in law.per_motor:
        fields.append(
            {
                "name": key,
                "size": n,
                "offset": offset,
                "unit": law.unit(key),
                "init": [float(v) for v in ctl.parameters[offset : offset + n]],
            }
        )
        offset += n
    for key in law.scalars:
        fields.append(
            {"name": key, "size": 1, "offset": offset, "unit": law.unit(key), "init": [float(ctl.parameters[offset])]}
        )
        offset += 1
    # the kernel reads the parameter struct's fields directly (no per-step copy into an array)
    p_elements = [
        f"params->{fl['name']}[{i}]" if fl["size"] > 1 else f"params->{fl['name']}"
        for fl in fields
        for i in range(int(fl["size"]))
    ]
    p_index = args.index("p")  # the parameter vector (control/laws.py names it)
    # what the step computes from the gains alone moves to _prepare (run when they change)
    hoisting = parameter_hoisting(f, p_index)
    ksig, body, prepare = {}, {}, {}
    ops = prepare_ops = None
    for t in targets:
        decl = f"const {prefix}_{name}_params{t.suffix} *params"
        printed = print_function(
            f, f"kernel_{name}", t, args, res, inputs_as={p_index: (decl, p_elements)}, hoisting=hoisting
        )
        ksig[t.precision], body[t.precision] = printed.signature, "\n".join(printed.body)
        ops = printed.ops
        if hoisting.derived:
            prep = print_preparation(f, f"derive_{name}", t, hoisting, p_index, (decl, p_elements))
            prepare[t.precision] = "\n".join(prep.body)
            prepare_ops = prep.ops
    state_init = [float(v) for v in ctl.state_init] if ctl.state_init is not None else []
    state_doc = law.state.value
    assert ops is not None, "a package has at least one target"
    return RenderedController(
        name,
        f"{prefix}_{name}",
        ctl.doc,
        repr(ctl.sample_period),
        fields,
        offset,
        max(ctl.n_state, 1),
        ksig,
        body,
        ops,
        state_init,
        state_doc,
        len(hoisting.derived),
        prepare,
        prepare_ops,
    )


def render_controllers(
    robot: Robot, controllers: list[Controller], gains_source: str, config: PackageConfig
) -> tuple[dict[str, bytes], list[dict]]:
    env = _environment()
    prefix = robot.name
    targets = config.targets()
    rendered = [render_controller(c, prefix, targets, robot.n) for c in controllers]
    ctx = dict(
        **_header_context(robot),
        gains_source=gains_source,
        controllers=rendered,
        targets=targets,
        units_per_count=[float(u) for u in robot.units_per_count],
        position_units=[robot.motor_units(i).position for i in range(robot.n)],
        full_scale=float(robot.command_full_scale),
    )
    files = {f"{prefix}_controllers.h": env.get_template("controllers.h.j2").render(ctx)}
    for t in targets:
        limits = {t.precision: [t.literal(float(x)) for x in robot.torque_limits]}
        files[f"{prefix}_controllers{t.suffix}.c"] = env.get_template("controllers.c.j2").render(
            ctx, target=t, limits=limits
        )
    manifest = [
        {
            "name": c.c_name,
            "doc": c.doc,
            "sample_period_s": float(c.sample_period),
            "parameters": [{"name": fl["name"], "size": fl["size"], "unit": fl["unit"]} for fl in c.fields],
            "state_size": c.n_state_c,
            "derived_size": c.n_derived,
            "operations": c.op_count.as_dict(),
            **({"prepare_operations": c.prepare_count.as_dict()} if c.prepare_count else {}),
        }
        for c in rendered
    ]
    return {k: v.encode("utf-8") for k, v in files.items()}, manifest
