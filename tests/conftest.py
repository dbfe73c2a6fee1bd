"""Shared, session-scoped fixtures: derivations are deterministic and take seconds, so each is done once."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from modelgen.description import load_robot
from modelgen.model.lagrange import derive
from modelgen.model.reference import ReferenceModel

# test markers (pyproject.toml's [tool.pytest.ini_options] markers), from the durations CI prints:
# node-id prefixes of tests and fixtures over 15 s on 2 cores (written by hand) and the modules that
# need QEMU, Dask or gate budgets
SLOW_TESTS = (
    "tests/test_accepted_inputs_build.py::test_every_accepted_input_builds",
    "tests/test_calibration.py::",
    "tests/test_controller_c.py::test_float_controllers_within_derived_bound",
    "tests/test_controller_c.py::test_double_controllers_match_casadi",
    "tests/test_hostile_text.py::test_random_text_compiles",
    "tests/test_identification.py::test_simulated_identification",
    "tests/test_import_urdf.py::test_imported_description_generates_c_equal_to_pinocchio",
    "tests/test_n_joints.py::test_every_law_for_a_six_joint_arm",
    "tests/test_own_robot.py::",
    "tests/test_pil.py::",
    "tests/test_targets.py::test_pil_of_controller2_on_each_target_equals_the_host_loop",
    "tests/test_records.py::test_report_shows_the_pil_instruction_counts",
    "tests/test_report.py::",
    "tests/test_zero_terms.py::test_a_zero_gravity_arm_through_derive_generate_and_build",
    "tests/test_closed_loop_c.py::",
    "tests/test_controller_law.py::test_the_tutorial_law",
    "tests/test_dask_tutorial.py::",
    "tests/test_urdf_tutorial.py::",
    "tests/test_codegen.py::test_double_matches_reference_at_10000_states",
)
# and every test over 3 s in a measured run (tests/slow_tests.txt, written by scripts/slow-tests)
SLOW_TESTS += tuple(
    line for line in (Path(__file__).parent / "slow_tests.txt").read_text().splitlines() if not line.startswith("#")
)
# fixtures over 3 s: whichever test sets one up first pays for it
SLOW_FIXTURES = {
    "sprinta_build", "chapter5", "builds", "installed_wheel", "site", "cluster", "mc_record", "one_identification",
    "setup", "report", "serial",
}  # fmt: skip
MODULE_MARKERS = {
    "qemu": ("test_budgets", "test_cycles", "test_firmware", "test_pil", "test_records", "test_targets"),
    "dask": ("test_batch", "test_cli_arguments", "test_dask_tutorial", "test_user_trajectory"),
    "gates": ("test_budgets",),
}


@pytest.hookimpl(tryfirst=True)  # before -m deselects by them
def pytest_collection_modifyitems(config, items):
    for item in items:
        module = item.nodeid.split("::")[0].rsplit("/", 1)[-1].removesuffix(".py")
        if item.nodeid.startswith(SLOW_TESTS) or SLOW_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)
        for marker, modules in MODULE_MARKERS.items():
            if module in modules:
                item.add_marker(getattr(pytest.mark, marker))


@pytest.fixture(scope="session")
def sprinta():
    return load_robot("sprinta")


@pytest.fixture(scope="session")
def planar2():
    return load_robot("planar2")


@pytest.fixture(scope="session")
def sprinta_model(sprinta):
    return derive(sprinta)


@pytest.fixture(scope="session")
def planar2_model(planar2):
    return derive(planar2)


def subnormals_lost() -> str | None:
    """What of IEEE subnormal arithmetic this thread has lost, or None: a shared library linked with
    -ffast-math (gcc 12 adds crtfastmath.o even to -shared) sets the loading thread's
    denormals-are-zero and flush-to-zero bits when it is loaded, for the rest of the process."""
    import numpy as np

    lost = []
    if not np.array([5e-324])[0] > 0:
        lost.append("denormals-are-zero")
    if (np.array([2.2250738585072014e-308]) / np.array([2.0]))[0] == 0:
        lost.append("flush-to-zero")
    return " and ".join(lost) or None


FP_MODE_LOST_AFTER: list[str] = []  # the first test of this process after which subnormals_lost()


@pytest.fixture(autouse=True)
def floating_point_mode_kept(request):
    """Every test leaves the process's floating-point mode as it found it. With denormals-are-zero
    set, scipy's k-d tree split at nextafter(0) = 5e-324 and recursed until the stack overflowed,
    killing an xdist worker tests later (ci46 and the CI run of 9ea12e0); this names the test
    instead."""
    yield
    lost = subnormals_lost()
    if lost:
        if not FP_MODE_LOST_AFTER:
            FP_MODE_LOST_AFTER.append(request.node.nodeid)
            pytest.fail(
                f"this test (or a fixture it set up) left {lost} set in the process (a library built "
                "with -ffast-math loaded with ctypes?): every later test in it computes differently"
            )
        pytest.fail(f"{lost} set since {FP_MODE_LOST_AFTER[0]}")


@pytest.fixture(scope="session")
def sprinta_ref(sprinta_model):
    return ReferenceModel(sprinta_model)


@pytest.fixture(scope="session")
def planar2_ref(planar2_model):
    return ReferenceModel(planar2_model)


@pytest.fixture(scope="session")
def sprinta_study(sprinta):
    """The SPRINTA's study: its model stages derived once, its runs memoised, shared by every module.
    Its runs are the whole loop in C, as `modelgen build`'s (the same numbers to rounding as the
    Python loop, which tests/test_closed_loop_c.py and test_batch.py compare, several times faster)."""
    from modelgen.analysis.study import Study
    from modelgen.sim.engines import Engine

    return Study(sprinta, engine=Engine.C)


def measured_lines() -> list[str]:
    """What this process's tests measured (budget counts, attack and mutation counts)."""
    import sys

    from codegen_support import MEASURED

    lines = list(MEASURED)
    tried = getattr(sys.modules.get("test_mutations"), "TRIED", None)
    if tried:
        lines.append(
            "mutation tests: "
            + ", ".join(f"{v} {k}" for k, v in sorted(tried.items()))
            + " mutated files tried; every one accepted or refused in one line (the tests fail otherwise)"
        )
    return lines


def pytest_sessionfinish(session):
    # an xdist worker hands its lines to the controller through a file beside its own temporary folder
    if hasattr(session.config, "workerinput"):
        lines = measured_lines()
        if lines:
            base = session.config._tmp_path_factory.getbasetemp()
            (base / "measured.txt").write_text("\n".join(lines) + "\n")


# under pytest-xdist, what each worker ran (seconds of setup, call and teardown) and when its last
# result came, from the start of the run: a worker done well before the end is idle time the
# scheduling left (printed at the end of a -n run)
WORKER_USE: dict[str, list[float]] = {}
RUN_START = time.monotonic()  # this module is imported as the run starts


def pytest_runtest_logreport(report):
    node = getattr(report, "node", None)  # the controller's record of the worker that ran it
    if node is None:
        return
    use = WORKER_USE.setdefault(node.gateway.id, [0.0, 0.0])
    use[0] += report.duration
    use[1] = time.monotonic() - RUN_START


def pytest_terminal_summary(terminalreporter, config):
    if WORKER_USE:
        wall = time.monotonic() - RUN_START
        terminalreporter.section("workers")
        for wid, (busy, last) in sorted(WORKER_USE.items()):
            terminalreporter.write_line(
                f"{wid}: {busy:.0f} s in tests, its last result at {last:.0f} s of the run's {wall:.0f} s"
            )
    lines = measured_lines()
    if not hasattr(config, "workerinput"):
        base = config._tmp_path_factory.getbasetemp()
        for f in sorted(base.glob("*/measured.txt")):
            lines += f.read_text().splitlines()
    if lines:
        terminalreporter.section("measured counts (budget tests)")
        for line in lines:
            terminalreporter.write_line(line)


def once_per_run(tmp_path_factory, worker_id, name, compute, encode, decode):
    """``compute()`` done once per test run: under pytest-xdist the first worker that needs it does
    it, under a lock in the run's shared temporary folder, and stores ``encode(result)`` (bytes)
    there; every worker returns ``decode`` of those bytes. Without xdist, ``compute()`` itself."""
    import fcntl

    if worker_id == "master":
        return compute()
    shared = tmp_path_factory.getbasetemp().parent  # one folder for every worker of this run
    record = shared / f"{name}.stored"
    with open(shared / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not record.exists():
            data = encode(compute())
            tmp = record.with_suffix(".partial")
            tmp.write_bytes(data)
            tmp.replace(record)
        return decode(record.read_bytes())


@pytest.fixture(scope="session")
def sprinta_direct_model(sprinta):
    """The direct motor-coordinate Lagrangian of the SPRINTA (tests/dynamics_direct.py, the
    independent route)."""
    from dynamics_direct import derive_direct

    return derive_direct(sprinta)


@pytest.fixture(scope="session")
def sprinta_build(tmp_path_factory, worker_id):
    """`modelgen build sprinta` run once per test run, as a user runs it (a fresh process in an empty
    folder). Under pytest-xdist the first worker that needs it builds it (once_per_run), and the
    others read the same folder (its tests only read it)."""
    import subprocess
    import sys

    from codegen_support import need

    for tool in ("arm-none-eabi-gcc", "qemu-system-arm", "valgrind"):
        need(tool)
    if worker_id == "master":
        cwd = tmp_path_factory.mktemp("user")
    else:
        cwd = tmp_path_factory.getbasetemp().parent / "sprinta_build"

    def build():
        cwd.mkdir(exist_ok=True)
        return subprocess.run(
            [sys.executable, "-m", "modelgen.cli", "build", "sprinta"],
            cwd=cwd,
            capture_output=True,
            text=True,
            timeout=1800,
        )

    def encode(proc):
        return json.dumps(
            {"args": proc.args, "returncode": proc.returncode, "stdout": proc.stdout, "stderr": proc.stderr}
        ).encode()

    def decode(data):
        d = json.loads(data)
        return subprocess.CompletedProcess(d["args"], d["returncode"], d["stdout"], d["stderr"])

    proc = once_per_run(tmp_path_factory, worker_id, "sprinta_build", build, encode, decode)
    return {"proc": proc, "out": cwd / "build" / "sprinta", "cwd": cwd}
