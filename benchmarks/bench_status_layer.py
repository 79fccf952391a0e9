"""What the FMI status layer (fmu_src/fmi2_functions.c) costs per FMU call: the HydraulicCylinder FMU as
built, against the same FMU with pythonfmu's binary put back in place of the layer, side by side in one run.

    python benchmarks/bench_status_layer.py [--calls 20000] [--instances 200] [--quick]
"""
import argparse
import shutil
import tempfile
import time
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from hydrocosim.build import LINUX_BINARIES, build_fmu

HELD = {"q": 1.396, "qd": 0.1, "u": 5e-7}


def unpacked(fmu, layer, root):
    """The FMU unpacked under root; without the layer, pythonfmu's binary takes its place."""
    where = Path(extract(str(fmu), unzipdir=str(root / ("layer" if layer else "pythonfmu"))))
    if not layer:
        binaries = where / LINUX_BINARIES
        shutil.move(binaries / "HydraulicCylinder_pythonfmu.so", binaries / "HydraulicCylinder.so")
    return where


def new(md, where, name):
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=str(where), modelIdentifier="HydraulicCylinder", instanceName=name)
    fmu.instantiate()
    return fmu


def per_call_us(md, where, calls):
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu = new(md, where, "timed")
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.setReal([vr[k] for k in HELD], list(HELD.values()))
    fmu.exitInitializationMode()
    out = [vr["p1"], vr["p2"], vr["Q"]]
    t0 = time.perf_counter()
    for _ in range(calls):
        fmu.getReal(out)
    get = (time.perf_counter() - t0) / calls * 1e6
    t0 = time.perf_counter()
    for i in range(calls // 10):
        fmu.doStep(i * 1e-4, 1e-4)
    step = (time.perf_counter() - t0) / (calls // 10) * 1e6
    fmu.terminate()
    fmu.freeInstance()
    return get, step


def per_instance_ms(md, where, instances):
    t0 = time.perf_counter()
    for i in range(instances):
        new(md, where, f"i{i}").freeInstance()
    return (time.perf_counter() - t0) / instances * 1e3


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000)
    parser.add_argument("--instances", type=int, default=200)
    parser.add_argument("--quick", action="store_true", help="2000 calls, 20 instances (a smoke test)")
    args = parser.parse_args(argv)
    if args.quick:
        args.calls, args.instances = 2000, 20
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        fmu = build_fmu("HydraulicCylinder", None, root / "fmus")
        md = read_model_description(str(fmu))
        rows = {}
        for layer in (True, False):
            where = unpacked(fmu, layer, root)
            rows[layer] = (*per_call_us(md, where, args.calls), per_instance_ms(md, where, args.instances))
    print(f"HydraulicCylinder, {args.calls} fmi2GetReal of 3 values, {args.calls // 10} fmi2DoStep of 0.1 ms, "
          f"{args.instances} fmi2Instantiate + fmi2FreeInstance")
    print("| binary | getReal (us) | doStep (us) | instantiate + free (ms) |")
    print("|---|---|---|---|")
    for layer, name in ((False, "pythonfmu's alone"), (True, "with the status layer")):
        print(f"| {name} | {rows[layer][0]:.1f} | {rows[layer][1]:.1f} | {rows[layer][2]:.2f} |")
    print("| ratio layer / alone | " + " | ".join(f"{rows[True][i] / rows[False][i]:.3f}" for i in range(3)) + " |")


if __name__ == "__main__":
    main()
