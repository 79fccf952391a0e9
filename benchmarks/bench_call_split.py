"""Benchmark: what one FMI call costs, split by layer, on the cylinder FMU and on a no-op pythonfmu FMU.

    python benchmarks/bench_call_split.py [--calls 20000] [--fmu-dir DIR]

In one process, best of 3 per row, microseconds per call:
- fmi2GetReal of one output and fmi2SetReal of one input, (a) called bare through ctypes on buffers made once
  (ctypes, the FMU's C status layer where it has one, pythonfmu's C++-to-Python call and the FMU's Python get
  or set), (b) through hydrocosim.fmi2.RealGroup (a + the master's status check and clock) and (c) through
  fmpy's FMU2Slave.getReal / setReal (a + lists converted to ctypes arrays at every call);
- fmi2DoStep of 1 ms, bare, on the cylinder with its inputs held (the physics) and on the no-op FMU;
- a bare ctypes call of a C function that does nothing the FMI way (libc's labs), the floor of ctypes itself;
- the same FMUs in the plain C host (tests/c_host/fmi2_host.c, compiled with gcc, run under an empty
  environment; the no-op FMU, a plain pythonfmu one, given libpython preloaded, PYTHONHOME and pythonfmu on
  PYTHONPATH): --c-steps steps of 1 ms with no output read and with one output read K = 20 times a step, best
  of 3 processes each: the difference over the K x steps reads is one fmi2GetReal from C, the run without
  reads over its steps one fmi2DoStep (with the host's loop).
The no-op FMU (benchmarks/noop_fmu.py) is pythonfmu's own Slave with pythonfmu's default get and set; the
cylinder runs this project's Slave template (fmu_src/hydrocosim_fmu_common.py). Their difference in (a) is
the template's share, the no-op's (a) less ctypes' floor is pythonfmu's.
"""
import argparse
import ctypes
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hosts import build_noop, machine

from hydrocosim.build import build_fmu
from hydrocosim.fmi2 import FmuArchive, FmuInstance

ROOT = Path(__file__).resolve().parents[1]
READS = 20  # reads of one output per step in the C host's second run


def per_call(fn, calls, repeat=3):
    """Best of repeat: microseconds per call of fn() over calls calls."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - t0) / calls * 1e6)
    return best


def unit(path, name, inputs):
    """An initialized FmuInstance of an FMU with the given {input: value}."""
    archive = FmuArchive(path)
    fmu = FmuInstance(archive, name, logging_on=False)
    fmu.enter_initialization(0.0, None)
    fmu.set_real(fmu.vr(list(inputs)), list(inputs.values()))
    fmu.exit_initialization()
    return archive, fmu


def rows(fmu, output, input_name, value, calls):
    raw = fmu._fmu
    functions, component = raw._functions, raw.component
    get, set_ = functions["fmi2GetReal"], functions["fmi2SetReal"]
    vr_out, vr_in = (ctypes.c_uint * 1)(*fmu.vr([output])), (ctypes.c_uint * 1)(*fmu.vr([input_name]))
    buf, given = (ctypes.c_double * 1)(), (ctypes.c_double * 1)(value)
    out_group, in_group = fmu.real_group(fmu.vr([output])), fmu.real_group(fmu.vr([input_name]))
    values = [value]
    step = functions["fmi2DoStep"]
    clock = [0.0]

    def do_step():
        status = step(component, ctypes.c_double(clock[0]), ctypes.c_double(1e-3), 1)
        if status > 1:
            raise RuntimeError(f"fmi2DoStep at t = {clock[0]:g} s returned {status}: {fmu.last_error()}")
        clock[0] += 1e-3
    count = [0]

    def fresh_set():  # a value not set before: RealGroup makes the call
        count[0] += 1
        in_group.set((value + 1e-15 * count[0],))
    return {
        "get, bare ctypes": per_call(lambda: get(component, vr_out, 1, buf), calls),
        "get, RealGroup": per_call(out_group.get, calls),
        "get, fmpy getReal": per_call(lambda: raw.getReal(list(vr_out)), calls),
        "set, bare ctypes": per_call(lambda: set_(component, vr_in, 1, given), calls),
        "set, RealGroup (a new value each call)": per_call(fresh_set, calls),
        "set, fmpy setReal": per_call(lambda: raw.setReal(list(vr_in), values), calls),
        "doStep 1 ms, bare": per_call(do_step, max(calls // 20, 200)),
    }


def c_host(tmp):
    """fmi2_host compiled with gcc against fmpy's FMI headers, or None without gcc."""
    import fmpy
    gcc = shutil.which("gcc")
    if gcc is None:
        return None
    exe = Path(tmp) / "fmi2_host"
    subprocess.run([gcc, "-std=c99", "-O2", f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-o", str(exe),
                    str(ROOT / "tests" / "c_host" / "fmi2_host.c"), "-ldl"], check=True)
    return exe


def plain_pythonfmu_env():
    """What a plain pythonfmu FMU needs from its host (this project's FMUs need nothing): libpython preloaded,
    this Python's home and pythonfmu on the path."""
    import sysconfig

    import pythonfmu
    lib = Path(sysconfig.get_config_var("LIBDIR")) / sysconfig.get_config_var("LDLIBRARY")
    return {"LD_PRELOAD": str(lib), "PYTHONHOME": sys.base_prefix,
            "PYTHONPATH": str(Path(pythonfmu.__file__).resolve().parents[1])}


def c_host_rows(exe, fmu, output, inputs, steps, where, env=None):
    """(us per fmi2DoStep with the host's loop, us per fmi2GetReal) of the FMU in the C host, under env -i with
    env added."""
    import zipfile

    from fmpy import read_model_description
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(where)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    base = [str(exe), str(where), md.coSimulation.modelIdentifier, md.guid, "0.001", str(steps)]
    for key, value in inputs.items():
        base += ["--set", f"{vr[key]}={float(value)!r}"]

    def best(cmd):
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            subprocess.run(cmd, stdout=subprocess.DEVNULL, check=True, env={"PATH": "/usr/bin:/bin", **(env or {})})
            times.append(time.perf_counter() - t0)
        return min(times)
    short = best([*base[:5], "1", *base[6:]])  # loading, instantiation, one step: the run's fixed cost
    bare = best(base)
    read = best([*base, "--out", ",".join([str(vr[output])] * READS)])
    return (bare - short) / (steps - 1) * 1e6, (read - bare) / (steps * READS) * 1e6


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20000)
    parser.add_argument("--fmu-dir", default=None)
    parser.add_argument("--c-steps", type=int, default=20000, help="steps of each C host run (0: no C host)")
    args = parser.parse_args()
    libc = ctypes.CDLL(None)
    floor = per_call(lambda: libc.labs(-3), args.calls)
    with tempfile.TemporaryDirectory(prefix="bench_call_split_") as tmp:
        cylinder = build_fmu("HydraulicCylinder", None, Path(args.fmu_dir) if args.fmu_dir else Path(tmp) / "fmus")
        noop = build_noop(Path(tmp) / "noop")
        cases = {"cylinder (this project's template)": (cylinder, "p1", "u", {"q": 1.396, "qd": 0.1, "u": 5e-7}, 5e-7),
                 "no-op (pythonfmu's defaults)": (noop, "y[1]", "u[1]", {"u[1]": 0.0}, 0.0)}
        table = {}
        exe = c_host(tmp) if args.c_steps > 0 else None
        for label, (path, output, input_name, inputs, value) in cases.items():
            archive, fmu = unit(path, label.split()[0], inputs)
            try:
                table[label] = rows(fmu, output, input_name, value, args.calls)
            finally:
                fmu.free()
                archive.close()
            if exe is not None:
                step, get = c_host_rows(exe, path, output, inputs, args.c_steps, Path(tmp) / label.split()[0],
                                        None if path == cylinder else plain_pythonfmu_env())
                table[label]["C host: fmi2GetReal (empty environment)"] = get
                table[label]["C host: fmi2DoStep of 1 ms with the host's loop"] = step
    labels = list(table)
    print(f"{machine()}; {args.calls} calls a row, best of 3; microseconds per call\n")
    print("| call | " + " | ".join(labels) + " |")
    print("|---|" + "---|" * len(labels))
    for key in table[labels[0]]:
        print(f"| {key} | " + " | ".join(f"{table[label][key]:.2f}" for label in labels) + " |")
    print(f"| a ctypes call of libc's labs (ctypes' floor) | {floor:.2f} | {floor:.2f} |")


if __name__ == "__main__":
    sys.exit(main())
