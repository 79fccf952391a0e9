"""Cross-host agreement: the exported seed scenario in libcosim (OSP and SSP), fmpy's container FMU and
fmpy's SSP runner, each against this project's master under the same algorithm (fixed-step Jacobi,
zero-order hold, 1e-4 s, first 0.1 s). Prints the largest relative difference per host.

    python benchmarks/verify_hosts.py [--fmu-dir build/fmus]

(The C host, tests/c_host/fmi2_host.c, is compared in tests/test_c_host.py: bit-identical.)
"""
import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from hydrocosim.build import build_fmu
from hydrocosim.export import export_container, export_osp, export_ssp, ssp_parameter_set
from hydrocosim.master import co_simulate
from hydrocosim.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
SEED = ROOT / "scenarios" / "seed_three_link.toml"
BENCH = ROOT / "scenarios" / "cylinder_bench.toml"
JACOBI = dict(stop_time=0.1, step=1e-4, algorithm="jacobi", extrapolation=0)
STATES = ["arm.q[1]", "arm.q[2]", "arm.q[3]", "G1.p1", "G1.p2", "G2.p1", "G2.p2", "G3.p1", "G3.p2", "G1.Q"]


def worst(got, ref, names, shift=0):
    return max(float(np.max(np.abs(np.asarray(got[n])[: len(ref.time) - shift] - ref[n][shift:]))
                     / np.max(np.abs(ref[n][shift:]))) for n in names)


def libcosim_run(execution, names, steps):
    from libcosimpy.CosimObserver import CosimObserver
    obs = CosimObserver.create_last_value()
    execution.add_observer(obs)
    idx = {}
    for n in names:
        inst, var = n.split(".", 1)
        i = execution.slave_index_from_instance_name(inst)
        idx[n] = (i, {v.name.decode(): v.reference for v in execution.slave_variables(i)}[var])
    rows = []
    for i in range(steps):
        if not execution.step():
            raise RuntimeError(f"libcosim could not complete step {i + 1}")
        rows.append([obs.last_real_values(i, [vr])[0] for i, vr in idx.values()])
    return {n: np.array(c) for n, c in zip(names, zip(*rows))}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--fmu-dir", default="build/fmus")
    args = parser.parse_args()
    for model, size in (("HydraulicCylinder", None), ("Mechanism", 3), ("ValveProgram", 3), ("ValveProgram", 1)):
        build_fmu(model, size, args.fmu_dir)  # before any host loads an FMU (see hydrocosim.build)
    after = load_scenario(SEED, propagation="after-step", **JACOBI)
    through = load_scenario(SEED, **JACOBI)
    m_after, m_through = co_simulate(after, fmu_dir=args.fmu_dir), co_simulate(through, fmu_dir=args.fmu_dir)
    bench = load_scenario(BENCH, propagation="after-step")
    m_bench = co_simulate(bench, fmu_dir=args.fmu_dir)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        saved = list(sys.path)
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        log_output_level(CosimLogLevel.ERROR)
        osp = export_osp(after, tmp / "osp", fmu_dir=args.fmu_dir)
        got = libcosim_run(CosimExecution.from_osp_config_file(str(osp)), STATES, 1000)
        rows.append(("libcosim, OSP export", "after-step", worst(got, m_after, STATES, shift=1)))
        ssp = export_ssp(after, tmp / "seed.ssp", fmu_dir=args.fmu_dir)
        got = libcosim_run(CosimExecution.from_ssp_file(str(ssp), step_size=100000), STATES, 1000)
        rows.append(("libcosim, SSP export", "after-step", worst(got, m_after, STATES, shift=1)))
        import fmpy
        from fmpy.ssp.simulation import simulate_ssp
        fmu = export_container(through, tmp / "arm.fmu", fmu_dir=args.fmu_dir)
        got = fmpy.simulate_fmu(str(fmu), stop_time=0.1, output_interval=1e-4, output=STATES)
        rows.append(("fmpy simulate_fmu, container export", "feedthrough", worst(got, m_through, STATES)))
        bssp = export_ssp(bench, tmp / "bench.ssp", fmu_dir=args.fmu_dir)
        got = simulate_ssp(str(bssp), stop_time=bench.settings.stop_time, step_size=bench.settings.step,
                           parameter_set=ssp_parameter_set(bssp))
        rows.append(("fmpy simulate_ssp, SSP export of cylinder_bench", "after-step",
                     worst(got, m_bench, ["G.p1", "G.p2", "G.Q"], shift=1)))
        sys.path[:] = saved
    print("| host | master's propagation | max relative difference |")
    print("|---|---|---:|")
    for host, prop, err in rows:
        print(f"| {host} | {prop} | {err:.1e} |")


if __name__ == "__main__":
    main()
