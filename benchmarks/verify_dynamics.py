"""Verification: the dynamics of the physics core and of the Mechanism FMU against MuJoCo.

    python benchmarks/verify_dynamics.py [--fmu-dir build/fmus] [--states 20] [--seed 1] [--quick]

For 1-, 3- and 10-link chains, planar and spatial, without and with gravity, prints one Markdown
table with the worst relative error over random states (q, qd, tau) of the core's M(q), bias forces
h(q, qd) and forward dynamics q'' against MuJoCo's mj_fullM, qfrc_bias and qacc, and of the
Mechanism FMU's qdd output (Q = tau) against MuJoCo's qacc. Relative error: ||a - b|| / max(||b||,
floor), the floor being 1e-3 times the size of the terms (it matters only where h or q'' vanish).
The FMUs are built with hydrocosim.build.build_fmu into --fmu-dir.
"""
import argparse
import sys
import time
import zlib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from fmu_helpers import Single  # noqa: E402
from hydrocosim.build import build_fmu  # noqa: E402
from hydrocosim.physics import dynamics as dyn  # noqa: E402
from mujoco_chain import (  # noqa: E402
    PLANAR,
    SPATIAL,
    MujocoChain,
    floors,
    mechanism_parameters,
    model_deviation,
    random_chain,
    random_state,
    relative_error,
)

LINKS = (1, 3, 10)
GRAVITIES = {"0": (0.0, 0.0, 0.0), "(0.3, -9.81, 1.2)": (0.3, -9.81, 1.2)}


def run_case(n, kind, gravity, states, seed, fmu_path):
    rng = np.random.default_rng(zlib.crc32(f"verify-{seed}-{n}-{kind}-{gravity}".encode()))
    chain, rpy = random_chain(rng, n, kind)
    mj = MujocoChain(chain, gravity)
    worst = {"model": model_deviation(mj.model, chain, gravity), "M": 0.0, "h": 0.0, "qdd": 0.0, "fmu": 0.0,
             "cond": 0.0}
    names = [f"qdd[{k}]" for k in range(1, n + 1)]
    for i in range(states):
        q, qd, tau = random_state(rng, n)
        if i == 0:  # a resting chain: gravity alone (nothing at all without gravity)
            qd, tau = np.zeros(n), np.zeros(n)
        m_ref, h_ref, qacc_ref = mj.all(q, qd, tau)
        h_floor, a_floor = floors(chain, m_ref, qd, tau, gravity)
        worst["cond"] = max(worst["cond"], float(np.linalg.cond(m_ref)))
        worst["M"] = max(worst["M"], relative_error(dyn.mass_matrix(chain, list(q)), m_ref))
        worst["h"] = max(worst["h"], relative_error(dyn.bias_forces(chain, list(q), list(qd), gravity), h_ref, h_floor))
        worst["qdd"] = max(worst["qdd"], relative_error(
            dyn.forward_dynamics(chain, list(q), list(qd), list(tau), gravity), qacc_ref, a_floor))
        with Single(fmu_path, parameters=mechanism_parameters(chain, rpy, gravity, q, qd)) as fmu:
            fmu.set({f"Q[{k + 1}]": tau[k] for k in range(n)})
            qdd = np.array(fmu.get(*names), dtype=float).reshape(n)
        worst["fmu"] = max(worst["fmu"], relative_error(qdd, qacc_ref, a_floor))
    return worst


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu-dir", default="build/fmus")
    parser.add_argument("--states", type=int, default=20, help="random states per case")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="2 states per case, 1 and 3 links (a smoke test)")
    args = parser.parse_args()
    links = (1, 3) if args.quick else LINKS
    if args.quick:
        args.states = 2
    import mujoco
    t0 = time.perf_counter()
    rows = ["| links | chain | gravity g | states | max cond(M) | MJCF data | core M | core h | core q'' "
            "| FMU q'' |", "|---|---|---|---|---|---|---|---|---|---|"]
    overall = 0.0
    for n in links:
        path = build_fmu("Mechanism", n, args.fmu_dir)
        for kind in (PLANAR, SPATIAL):
            for label, gravity in GRAVITIES.items():
                w = run_case(n, kind, gravity, args.states, args.seed, path)
                overall = max(overall, w["M"], w["h"], w["qdd"], w["fmu"])
                rows.append(f"| {n} | {kind} | {label} | {args.states} | {w['cond']:.1e} | {w['model']:.1e} "
                            f"| {w['M']:.1e} | {w['h']:.1e} | {w['qdd']:.1e} | {w['fmu']:.1e} |")
    print(f"Dynamics against MuJoCo {mujoco.__version__}: worst relative error over random states "
          f"(seed {args.seed}); MJCF data: largest absolute difference of the compiled model from the chain.")
    print()
    print("\n".join(rows))
    print()
    print(f"worst overall: {overall:.1e} (target 1e-9); {time.perf_counter() - t0:.1f} s")
    return 0 if overall <= 1e-9 else 1


if __name__ == "__main__":
    sys.exit(main())
