"""Processor-in-the-loop: the float32 controller step cross-compiled for the Cortex-M4F and run under
QEMU, in closed loop with the host's plant, against the same step compiled for the host. Both are
IEEE single precision with no contraction (-std=c99), so the tolerance is zero: every torque of
every sample, and so every metric, is bit for bit the host's."""

from __future__ import annotations

import numpy as np
import pytest
from codegen_support import need

from modelgen.analysis.pil import generated_step_run
from modelgen.description.budget_file import load_budgets


@pytest.mark.parametrize(
    "controller, model", [("controller2", "simplified"), ("controller2", "full"), ("pid", "simplified")]
)
def test_pil_equals_the_host_float32_loop(sprinta, sprinta_study, controller, model):
    need("arm-none-eabi-gcc")
    need("qemu-system-arm")
    cfg = sprinta_study.comparison_config
    host = generated_step_run(sprinta_study, controller, "straight_line", "host-f32", model, cfg)
    pil = generated_step_run(sprinta_study, controller, "straight_line", "pil", model, cfg)
    np.testing.assert_array_equal(pil.tau, host.tau)
    np.testing.assert_array_equal(pil.q, host.q)
    counts = pil.metrics.pop("pil_step_instructions")
    assert pil.metrics.pop("provenance")["engine"] == "pil" and host.metrics.pop("provenance")["engine"] == "host-f32"
    assert pil.metrics == host.metrics
    # the target counted every sample's step; the worst along the motion is within the step's budget
    assert counts["samples"] == len(counts["per_sample"]) > 1000
    c_name = sprinta_study.controller(controller, model).c_name
    limit = load_budgets(sprinta).limits[c_name]["m4_instructions"]
    assert 0 < counts["min"] <= counts["mean"] <= counts["max"] <= limit
