"""The shape of the code: one package per pipeline stage, imports only upstream, no private names
across packages, lint, format and types clean, and a wheel that works outside the repository."""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

import pytest
from codegen_support import GENERATED, need, tree

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "modelgen"
STAGES = ("description", "model", "control", "codegen", "verify", "sim", "analysis", "report")


def _tool(name: str) -> str:
    path = shutil.which(name) or str(Path(sys.executable).with_name(name))
    if not Path(path).exists():
        need(name)
    return path


def test_every_stage_is_a_package():
    for stage in STAGES:
        assert (PACKAGE / stage / "__init__.py").is_file(), stage
    flat = sorted(p.name for p in PACKAGE.glob("*.py"))
    assert flat == ["__init__.py", "__main__.py", "api.py", "errors.py", "fileio.py", "pipeline.py", "starter.py"], flat


def test_import_contracts_hold():
    """import-linter's layers contracts (pyproject.toml): a stage imports only from stages upstream, and
    inside the model stage the routes sit above the catalogue above the typed interfaces (no cycles)."""
    proc = subprocess.run([_tool("lint-imports"), "--no-cache"], cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "2 kept, 0 broken" in proc.stdout, proc.stdout


def _owner(module: str) -> str:
    """modelgen.model.dynamics -> modelgen.model; modelgen.cli -> modelgen.cli."""
    parts = module.split(".")
    return ".".join(parts[:2])


def test_no_private_name_crosses_a_package():
    offences = []
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(ROOT).with_suffix("")
        module = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("modelgen"):
                if _owner(node.module) == _owner(module):
                    continue
                for alias in node.names:
                    if alias.name.startswith("_") and alias.name != "__version__":
                        offences.append(f"{module} imports {node.module}.{alias.name}")
            if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
                if isinstance(node.value, ast.Name) and node.value.id in ("plots", "codegen", "package", "study"):
                    offences.append(f"{module} uses {node.value.id}.{node.attr}")
    assert not offences, offences


LINTED = ("modelgen", "templates", "tests", "benchmarks")


def test_ruff_lint_and_format_are_clean():
    ruff = _tool("ruff")
    lint = subprocess.run([ruff, "check", *LINTED], cwd=ROOT, capture_output=True, text=True)
    assert lint.returncode == 0, lint.stdout + lint.stderr
    fmt = subprocess.run([ruff, "format", "--check", *LINTED], cwd=ROOT, capture_output=True, text=True)
    assert fmt.returncode == 0, fmt.stdout + fmt.stderr


def test_mypy_is_clean():
    proc = subprocess.run(
        [sys.executable, "-m", "mypy", "--no-incremental"], cwd=ROOT, capture_output=True, text=True, timeout=900
    )
    assert proc.returncode == 0, proc.stdout[-6000:] + proc.stderr[-2000:]


def test_public_functions_are_typed():
    """Every public function of the stage packages states its parameter and return types."""
    untyped = []
    for path in PACKAGE.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in tree.body:
            fns = [node] if isinstance(node, ast.FunctionDef) else []
            if isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
                fns += [f for f in node.body if isinstance(f, ast.FunctionDef)]
            for f in fns:
                if f.name.startswith("_"):
                    continue
                args = [a for a in f.args.args + f.args.kwonlyargs if a.arg not in ("self", "cls")]
                if f.returns is None or any(a.annotation is None for a in args):
                    untyped.append(f"{path.relative_to(ROOT)}:{f.lineno} {f.name}")
    assert not untyped, untyped


@pytest.fixture(scope="module")
def installed_wheel(tmp_path_factory):
    """The wheel built from the repository, installed into a fresh virtual environment.

    The environment sees the machine's packages (CasADi, SymPy, ...) but not the repository: the
    wheel is installed without dependencies and every command runs from a folder outside it."""
    tmp = tmp_path_factory.mktemp("wheel")
    dist = tmp / "dist"
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", str(dist), str(ROOT)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    wheels = list(dist.glob("modelgen-*.whl"))
    assert len(wheels) == 1, wheels
    env_dir = tmp / "venv"
    # the environment sees the packages of the interpreter running the tests, whichever it is (the
    # system's as root in CI, a user's venv whose base interpreter has no CasADi): its site folders go
    # on a .pth, after the venv's own (which gets the wheel); the repository itself is not one of them
    venv.EnvBuilder(system_site_packages=False, with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    own = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    running = [
        p
        for p in sys.path
        if Path(p).name in ("site-packages", "dist-packages") and Path(p).resolve() != ROOT.resolve()
    ]
    (Path(own) / "running_interpreter.pth").write_text("".join(f"{p}\n" for p in running))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(python),
            "install",
            "--no-deps",
            "--ignore-installed",
            "--disable-pip-version-check",
            str(wheels[0]),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    outside = tmp / "elsewhere"
    outside.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PATH"] = f"{env_dir / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    where = subprocess.run(
        [str(python), "-c", "import modelgen, modelgen.templates as t; print(modelgen.__file__); print(t.__file__)"],
        cwd=outside,
        env=env,
        capture_output=True,
        text=True,
    )
    assert where.returncode == 0, where.stderr
    for line in where.stdout.split():
        assert Path(line).is_relative_to(env_dir), f"imported from outside the fresh environment: {line}"
    return env_dir, outside, env


def test_wheel_generates_the_committed_package_outside_the_repository(installed_wheel):
    env_dir, outside, env = installed_wheel
    proc = subprocess.run(
        [str(env_dir / "bin" / "modelgen"), "generate", "sprinta", "--out", "pkg"],
        cwd=outside,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    made = tree(outside / "pkg")
    committed = tree(GENERATED / "sprinta")
    assert sorted(made) == sorted(committed)
    assert [k for k in made if made[k] != committed[k]] == []


def test_wheel_measures_the_budgets_outside_the_repository(installed_wheel):
    for t in ("arm-none-eabi-gcc", "qemu-system-arm", "valgrind"):
        need(t)
    env_dir, outside, env = installed_wheel
    proc = subprocess.run(
        [str(env_dir / "bin" / "modelgen"), "budget", "sprinta", "--out", "budgets.json"],
        cwd=outside,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "all budgets met" in proc.stdout
    assert "Traceback" not in proc.stderr


def test_readme_api_example_runs(tmp_path):
    """The README's Python example, as a newcomer would paste it."""
    text = (ROOT / "README.md").read_text()
    start = text.index("```python\n", text.index("## Python API")) + len("```python\n")
    code = text[start : text.index("```", start)]
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (tmp_path / "out" / "sprinta" / "sprinta.h").is_file()
    printed = ast.literal_eval(proc.stdout.strip().splitlines()[-1])  # |E|max per motor, counts
    assert len(printed) == 3 and all(0 < v < 20_000 for v in printed), printed


def test_templates_package_imports_nothing_of_modelgen():
    """modelgen.templates is outside the linted folder; it must stay the bottom of the layers."""
    tree = ast.parse((ROOT / "templates" / "__init__.py").read_text())
    imported = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module]
    imported += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    assert not [m for m in imported if m.startswith("modelgen")], imported
