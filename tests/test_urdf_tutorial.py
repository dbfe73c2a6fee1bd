"""The walk-through of docs/tutorials/urdf.md run as written: a 3-joint arm's URDF to a model
package (checked here against Pinocchio on the same file), a description, starter data files, a
verified build and a simulation (issue 26)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from cli_support import modelgen_succeeds
from codegen_support import REFERENCE_BUILD, tutorial_page

from modelgen.description.urdf import load_chain
from modelgen.verify.c_library import CLibrary, compile_shared

pin = pytest.importorskip("pinocchio")
from test_urdf import compare, pinocchio_chain  # noqa: E402

TUTORIAL = Path(__file__).resolve().parents[1] / "docs" / "tutorials" / "urdf.md"


def test_the_urdf_walk_through_runs_as_written(tmp_path):
    files, commands = tutorial_page(TUTORIAL)
    assert set(files) == {"arm3.urdf"}
    (tmp_path / "arm3.urdf").write_text(files["arm3.urdf"])
    assert [c[:2] for c in commands] == [
        ["modelgen", "urdf"],
        ["modelgen", "import-urdf"],
        ["modelgen", "init"],
        ["modelgen", "build"],
        ["modelgen", "simulate"],
    ]
    out = []
    for c in commands:
        out.append(modelgen_succeeds(*c[1:], cwd=tmp_path))

    # the package of `modelgen urdf` against Pinocchio's algorithms on the same URDF
    urdf = tmp_path / "arm3.urdf"
    chain = load_chain(urdf)
    pkg = tmp_path / "arm3_pkg"
    lib = CLibrary(compile_shared(pkg, tmp_path / "lib", extra=REFERENCE_BUILD), pkg / "manifest.json")
    worst = compare(chain, pinocchio_chain(urdf, chain), lib, 200, seed=3)
    print("arm3.urdf: modelgen urdf vs Pinocchio, worst relative error at 200 states:", worst)
    assert all(v < 1e-12 for k, v in worst.items() if k != "skew"), worst

    # import-urdf's description, init's data files, a build whose checks all pass
    assert "wrote arm3.toml" in out[1].stdout
    for kind in ("controllers", "study", "plant", "budgets"):
        assert f"wrote arm3.{kind}.toml" in out[2].stdout
    assert "build passed" in out[3].stdout
    summary = json.loads((tmp_path / "build_arm3" / "summary.json").read_text())
    assert all(c["passed"] is not False for c in summary["checks"]), summary["checks"]
    assert next(c for c in summary["checks"] if c["name"] == "C controller steps = CasADi controllers")["passed"]
    manifest = json.loads((tmp_path / "build_arm3" / "c" / "manifest.json").read_text())
    assert manifest["route"].startswith("Lagrange")  # three quarter-turn joints, as the page says
    assert (tmp_path / "build_arm3" / "report" / "report.html").exists()
    metrics = json.loads((tmp_path / "sim" / "metrics.json").read_text())
    assert metrics["controller"] == "computed_torque" and metrics["plant"] == "realistic"
