"""Pinocchio's C++ RNEA and ABA as a peer in the benchmarks: a main built from a serial chain's own
numbers (``modelgen.description.urdf.Chain``: joint placements, axes, inertias; the pin wheel ships
no URDF parser headers), compiled once per chain and cached by the source's hash, timed over 256
random states, best of 200 passes.

Needs the pin wheel and the cmeel-eigen wheel (Eigen's headers); all cmeel wheels install into one
``cmeel.prefix`` folder, found through example-robot-data's or pin's distribution.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import subprocess
from pathlib import Path

# the defines Pinocchio's own CMake config exports (its joint variant exceeds Boost's default)
DEFINES = [
    "-DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS",
    "-DBOOST_MPL_LIMIT_LIST_SIZE=30",
    "-DBOOST_MPL_LIMIT_VECTOR_SIZE=30",
    "-DBOOST_FUSION_INVOKE_MAX_ARITY=12",
]


def robot_data() -> Path:
    """The cmeel.prefix folder (headers, example-robot-data's URDFs)."""
    for dist in ("example-robot-data", "pin"):
        try:
            return Path(str(importlib.metadata.distribution(dist).locate_file("cmeel.prefix")))
        except importlib.metadata.PackageNotFoundError:
            continue
    raise SystemExit("the pin wheel is not installed (pip install pin cmeel-eigen)")


def _joint_model(j) -> str:
    axes = {(1.0, 0.0, 0.0): "X", (0.0, 1.0, 0.0): "Y", (0.0, 0.0, 1.0): "Z"}
    letter = axes.get(tuple(j.axis))
    kind = "R" if j.kind == "revolute" else "P"
    if letter:
        return f"pinocchio::JointModel{kind}{letter}()"
    ax = ", ".join(repr(x) for x in j.axis)
    name = "RevoluteUnaligned" if j.kind == "revolute" else "PrismaticUnaligned"
    return f"pinocchio::JointModel{name}(Eigen::Vector3d({ax}))"


def cpp_source(chain, q, qd, qdd) -> str:
    """A C++ main building Pinocchio's model of ``chain``; prints tau = rnea(q, qd, qdd), the ns of
    rnea, the ns of aba, and aba(q, qd, tau) (which must give qdd back)."""
    lines = []
    for i, (j, b) in enumerate(zip(chain.joints, chain.bodies)):
        R = ", ".join(repr(x) for row in j.rotation for x in row)
        p = ", ".join(repr(x) for x in j.translation)
        c = ", ".join(repr(x) for x in b.com)
        inertia = ", ".join(repr(x) for row in b.inertia for x in row)
        lines.append(
            f"  {{ Eigen::Matrix3d R; R << {R}; Eigen::Matrix3d I; I << {inertia};\n"
            f'    parent = model.addJoint(parent, {_joint_model(j)}, pinocchio::SE3(R, Eigen::Vector3d({p})), "j{i}");\n'
            f"    model.appendBodyToJoint(parent, pinocchio::Inertia({b.mass!r}, Eigen::Vector3d({c}), "
            "pinocchio::Symmetric3(I)), pinocchio::SE3::Identity()); }"
        )
    vec = lambda v: ", ".join(repr(float(x)) for x in v)  # noqa: E731
    g = vec(chain.gravity)
    return f"""#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <chrono>
#include <cstdio>
#include <vector>
template <class F> static double best_ns(int n, F f) {{
  double best = 1e30;
  for (int rep = 0; rep < 200; ++rep) {{
    auto t0 = std::chrono::steady_clock::now();
    for (int k = 0; k < n; ++k) f(k);
    double ns = std::chrono::duration<double, std::nano>(std::chrono::steady_clock::now() - t0).count() / n;
    if (ns < best) best = ns;
  }}
  return best;
}}
int main() {{
  pinocchio::Model model;
  pinocchio::JointIndex parent = 0;
{chr(10).join(lines)}
  model.gravity.linear(Eigen::Vector3d({g}));
  pinocchio::Data data(model);
  const int n = model.nv;
  Eigen::VectorXd q0(n), v0(n), a0(n);
  q0 << {vec(q)}; v0 << {vec(qd)}; a0 << {vec(qdd)};
  pinocchio::rnea(model, data, q0, v0, a0);
  Eigen::VectorXd tau0 = data.tau;
  for (int i = 0; i < n; ++i) std::printf("%.17g ", tau0[i]);
  std::printf("\\n");
  const int N = 256;
  std::vector<Eigen::VectorXd> q(N), v(N), a(N);
  for (int k = 0; k < N; ++k) {{ q[k] = Eigen::VectorXd::Random(n); v[k] = Eigen::VectorXd::Random(n); a[k] = Eigen::VectorXd::Random(n); }}
  volatile double sink = 0;
  std::printf("%.1f\\n", best_ns(N, [&](int k) {{ pinocchio::rnea(model, data, q[k], v[k], a[k]); sink = sink + data.tau[0]; }}));
  std::printf("%.1f\\n", best_ns(N, [&](int k) {{ pinocchio::aba(model, data, q[k], v[k], a[k]); sink = sink + data.ddq[0]; }}));
  /* the generated bench main's protocol: one state nudged by 1e-9 (i & 7), 200000 calls, the mean */
  const int CALLS = 200000;
  Eigen::VectorXd qs = q0;
  auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < CALLS; ++i) {{ qs[0] = q0[0] + 1e-9 * (i & 7); pinocchio::rnea(model, data, qs, v0, a0); sink = sink + data.tau[0]; }}
  auto t1 = std::chrono::steady_clock::now();
  for (int i = 0; i < CALLS; ++i) {{ qs[0] = q0[0] + 1e-9 * (i & 7); pinocchio::aba(model, data, qs, v0, tau0); sink = sink + data.ddq[0]; }}
  auto t2 = std::chrono::steady_clock::now();
  std::printf("%.1f %.1f\\n", std::chrono::duration<double, std::nano>(t1 - t0).count() / CALLS,
              std::chrono::duration<double, std::nano>(t2 - t1).count() / CALLS);
  pinocchio::aba(model, data, q0, v0, tau0);
  for (int i = 0; i < n; ++i) std::printf("%.17g ", data.ddq[i]);
  std::printf("\\n");
  /* the last joint's Jacobian (forward kinematics included), as the generated end_jacobian */
  pinocchio::Data::Matrix6x J = pinocchio::Data::Matrix6x::Zero(6, n);
  std::printf("%.1f\\n", best_ns(N, [&](int k) {{ J.setZero(); pinocchio::computeJointJacobian(model, data, q[k], model.njoints - 1, J); sink = sink + J(0, 0); }}));
  return 0;
}}
"""


def pinocchio_jacobian_ns(chain, q, qd, qdd) -> float:
    """ns per computeJointJacobian of the chain's last joint (its forward kinematics included), the
    best of 200 passes over 256 random states, in the same compiled main as :func:`pinocchio_ns`."""
    return float(_run(chain, q, qd, qdd)[5])


def _run(chain, q, qd, qdd) -> list[str]:
    src = cpp_source(chain, q, qd, qdd)
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "modelgen" / "pinocchio-bench"
    cache.mkdir(parents=True, exist_ok=True)
    key = hashlib.sha256(src.encode()).hexdigest()[:16]
    exe = cache / f"pin_{key}"
    if not exe.exists():
        P = robot_data()
        (cache / f"pin_{key}.cpp").write_text(src)
        cmd = ["g++", "-O3", "-DNDEBUG", "-march=native", "-std=c++17", *DEFINES, str(cache / f"pin_{key}.cpp"),
               f"-I{P / 'include'}", f"-I{P / 'include' / 'eigen3'}", "-o", str(exe)]  # fmt: skip
        subprocess.run(cmd, check=True, capture_output=True)
    return subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split("\n")


def pinocchio_ns(chain, q, qd, qdd) -> tuple[list[float], float, float, tuple[float, float]]:
    """(rnea(q, qd, qdd), ns per rnea, ns per aba, (rnea, aba) ns under the generated bench main's
    protocol) of Pinocchio's C++ on ``chain``: the best of 200 passes over 256 random states, and
    the mean of 200 000 calls at (q, qd, qdd). Checks that aba inverts rnea at that state."""
    out = _run(chain, q, qd, qdd)
    tau = [float(x) for x in out[0].split()]
    same = tuple(float(x) for x in out[3].split())
    back = [float(x) for x in out[4].split()]
    scale = max(max(abs(float(x)) for x in qdd), 1e-300)
    assert max(abs(a - float(b)) for a, b in zip(back, qdd)) / scale < 1e-9, (back, list(qdd))
    return tau, float(out[1]), float(out[2]), (same[0], same[1])
