"""Run a study's cases on dask.distributed: an embedded LocalCluster listening on loopback by default,
or an existing scheduler given by its address. Cases run in worker processes (pythonfmu FMUs share one
interpreter and its lock, so threads would not help); each worker unpacks the FMUs once and reuses them.
Results go to one Parquet table, rewritten atomically after every finished case, so that a rerun
resumes where a sweep stopped: each case is keyed by a digest of what determines its result (the loaded
scenario, the FMU files, its parameter values, the metric definitions) and runs again when its key changed."""
import collections
import dataclasses
import hashlib
import json
import logging
import os
import tempfile
import time
from pathlib import Path

from .build import DEFAULT_FMU_DIR, fmu_paths
from .errors import InputError, SimulationError
from .study import case_scenario, metric

# the parts of a case's key, each with the reason a case reruns when it changes
KEY_PARTS = {"parameters_key": "parameters", "scenario_key": "scenario", "fmu_key": "FMUs", "metrics_key": "metrics"}
SKIPPED = "key unchanged"
SCENARIO_SKIP = ("path", "description", "reference", "variables")

# per worker process: the FMU files of a sweep unpacked once (digest -> {file name: FmuArchive})
_WORKER_FMUS = {}


def fmu_bundle(scenario, fmu_dir=DEFAULT_FMU_DIR):
    """{file name: bytes} of every FMU the scenario needs, and {instance: file name}."""
    files, placement = {}, {}
    for inst_name, path in fmu_paths(scenario, fmu_dir).items():
        name = f"{hashlib.sha256(str(path).encode()).hexdigest()[:8]}_{path.name}"
        files.setdefault(name, path.read_bytes())
        placement[inst_name] = name
    return files, placement


def _quiet(message):
    pass


def _archives(files):
    """The bundle's FMUs on this worker, unpacked on first use: {file name: (path, FmuArchive)}."""
    from .fmi2 import FmuArchive
    digest = hashlib.sha256(b"".join(hashlib.sha256(data).digest() for _, data in sorted(files.items()))).hexdigest()
    if digest not in _WORKER_FMUS:
        folder = Path(tempfile.mkdtemp(prefix="hydrocosim_sweep_"))
        loaded = {}
        for name, data in files.items():
            path = folder / name
            path.write_bytes(data)
            loaded[name] = (path, FmuArchive(path))
        _WORKER_FMUS[digest] = loaded
    return _WORKER_FMUS[digest]


def run_case(scenario, index, values, metrics, bundle):
    """One case: the scenario with `values`, co-simulated; a row of parameters, metrics, status, error."""
    from .master import co_simulate
    files, placement = bundle
    row = {"case": index, **{f"{k[0]}.{k[1]}": v for k, v in values.items()},
           **{name: float("nan") for name in metrics}, "status": "ok", "error": "", "wall_time": 0.0}
    t0 = time.perf_counter()
    try:
        sc = case_scenario(scenario, values)
        loaded = _archives(files)
        fmus = {name: loaded[placement[name]][0] for name in sc.instances}
        results = co_simulate(sc, fmus, archives={path: archive for path, archive in loaded.values()},
                              notify=_quiet)  # a case's stiffness warning stays in its stats, not a worker's log
        for name, spec in metrics.items():
            row[name] = metric(results, spec)
    except InputError as error:
        row.update(status="invalid", error=str(error.args[0]))
    except SimulationError as error:
        row.update(status="failed", error=str(error.args[0]))
    except Exception as error:  # a case must not take the sweep down; the row says what happened
        row.update(status="failed", error=f"{type(error).__name__}: {error}")
    row["wall_time"] = time.perf_counter() - t0
    return row


def read_table(path):
    """The rows of a sweep's Parquet table, [] if there is none."""
    import pyarrow.parquet as pq
    path = Path(path)
    return pq.read_table(path).to_pylist() if path.is_file() else []


def write_table(rows, path):
    """All rows, sorted by case, to Parquet: a temporary file renamed over the old table."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        columns = list(dict.fromkeys(c for r in rows for c in r))  # every row the same columns, in order
        rows = [{c: r.get(c) for c in columns} for r in sorted(rows, key=lambda r: r["case"])]
        pq.write_table(pa.Table.from_pylist(rows), tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def connect(scheduler=None, workers=2, dashboard=False):
    """(client, cluster or None): a client of the scheduler at `scheduler`, or of an embedded LocalCluster
    of `workers` single-threaded processes on 127.0.0.1 (its dashboard on a free port there with `dashboard`)."""
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            return Client(scheduler, timeout="5s"), None
        except (OSError, TimeoutError, ValueError) as error:
            raise InputError(f"--scheduler {scheduler}: no Dask scheduler answers there ({error})") from None
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address="127.0.0.1:0" if dashboard else None, silence_logs=logging.ERROR)
    return Client(cluster), cluster


def default_out_dir(scenario_path):
    """results/<stem> when the scenario's stem already ends in "_study" (seed_study.toml -> results/seed_study),
    else results/<stem>_study, apart from the results/<stem> that `hydrocosim run` writes."""
    stem = Path(scenario_path).stem
    return Path("results") / (stem if stem.endswith("_study") else f"{stem}_study")


def _digest(data):
    return hashlib.sha256(json.dumps(data, sort_keys=True, separators=(",", ":"), default=str).encode()).hexdigest()


def _plain(obj, skip=()):
    """A loaded scenario's objects as JSON data: dataclasses as tables of their fields (but `skip`), paths by name."""
    if dataclasses.is_dataclass(obj):
        return {f.name: _plain(getattr(obj, f.name), skip) for f in dataclasses.fields(obj) if f.name not in skip}
    if isinstance(obj, dict):
        return {str(k): _plain(v, skip) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v, skip) for v in obj]
    if isinstance(obj, Path):
        return obj.name
    return obj


def scenario_data(scenario, swept=()):
    """What of a loaded scenario determines a case's run, as data: its instances (model, size, parameters and
    fixed inputs, but not the values of the swept parameters, which each case sets), connections, settings
    (as loaded: overrides of load_scenario included) and record. Not its file's path, description or
    [reference] table, nor the variables' declarations (the FMU files' digests stand for those)."""
    data = _plain(scenario, SCENARIO_SKIP)
    for inst_name, pname in swept:
        data["instances"][inst_name]["parameters"].pop(pname, None)
    return data


def case_keys(scenario, study, bundle):
    """For each case {part: digest} of what determines its result (the scenario, the FMU files, its parameter
    values, the metric definitions) and "key", the digest of them all."""
    files, placement = bundle
    common = {"scenario_key": _digest(scenario_data(scenario, study.parameters)),
              "fmu_key": _digest({inst: hashlib.sha256(files[name]).hexdigest() for inst, name in placement.items()}),
              "metrics_key": _digest(study.metrics)}
    out = []
    for values in study.cases:
        parts = {**common, "parameters_key": _digest({f"{k[0]}.{k[1]}": v for k, v in values.items()})}
        out.append({"key": _digest([parts[p] for p in KEY_PARTS]), **parts})
    return out


def _rerun_reason(parts, same_key, same_case):
    """Why a case runs: new, the parts of its key that changed since the table's row of that case, or a failure."""
    if same_key is not None:
        return "failed before"
    if same_case is None:
        return "new"
    if not same_case.get("key"):
        return "without key (older table)"
    changed = [KEY_PARTS[p] for p in KEY_PARTS if same_case.get(p) != parts[p]]
    return ", ".join(changed) + " changed"


def plan(keys, previous):
    """(rows kept, [(case, reason)] to run): a case whose key is in the earlier table with status ok is skipped
    (its row kept, renumbered if need be), every other case runs, with the reason."""
    by_key = {}
    for r in previous:  # an ok row of a key before a failed one
        if r.get("key") and (r["key"] not in by_key or r.get("status") == "ok"):
            by_key[r["key"]] = r
    by_case = {r.get("case"): r for r in previous}
    kept, todo = [], []
    for i, parts in enumerate(keys):
        old = by_key.get(parts["key"])
        if old is not None and old.get("status") == "ok":
            kept.append({**old, "case": i, "reason": SKIPPED})
        else:
            todo.append((i, _rerun_reason(parts, old, by_case.get(i))))
    return kept, todo


def _dashboard_check(scheduler):
    if scheduler:
        raise InputError("--dashboard: shows the embedded LocalCluster; a running scheduler serves its own "
                         "dashboard (dask scheduler --dashboard-address)")
    try:
        import bokeh  # noqa: F401  (distributed serves the dashboard with it)
    except ImportError:
        raise InputError("--dashboard: needs bokeh, which is not installed: pip install bokeh "
                         "(or pip install -e \".[dashboard]\")") from None


def sweep(scenario, study, out_dir, scheduler=None, workers=2, fmu_dir=DEFAULT_FMU_DIR, progress=True,
          on_result=None, dashboard=False):
    """Run the study's cases whose key is not in out_dir/study.parquet with status ok; returns (all rows, rows
    run now). Every row has its key, its parts and the reason it ran (or SKIPPED)."""
    if dashboard:
        _dashboard_check(scheduler)
    table = Path(out_dir) / "study.parquet"
    bundle = fmu_bundle(scenario, fmu_dir)
    keys = case_keys(scenario, study, bundle)
    rows, todo = plan(keys, read_table(table))
    if not todo:
        write_table(rows, table)
        if dashboard:
            print("dashboard: not started, no case to run", flush=True)
        return rows, []
    client, cluster = connect(scheduler, workers, dashboard)
    if dashboard:
        print(f"dashboard: {cluster.dashboard_link}", flush=True)
    try:
        new = _run(client, scenario, study, bundle, [(i, study.cases[i], keys[i], why) for i, why in todo], rows,
                   table, progress, on_result)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return rows, new


def _run(client, scenario, study, bundle, todo, rows, table, progress, on_result):
    """Submit the cases of `todo`, append each finished row to `rows` and rewrite the table; the rows run now."""
    from distributed import as_completed
    shared = client.scatter(bundle, broadcast=True)
    futures = {client.submit(run_case, scenario, i, values, study.metrics, shared, pure=False,
                             key=f"hydrocosim-case-{i}-{os.getpid()}-{time.time_ns()}"): (parts, why)
               for i, values, parts, why in todo}
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(study.cases), initial=len(rows), unit="case", desc="sweep")
    new = []
    for future in as_completed(futures):
        parts, why = futures[future]
        row = {**future.result(), **parts, "reason": why}
        new.append(row)
        rows.append(row)
        write_table(rows, table)
        if bar:
            bar.set_postfix(failed=sum(r["status"] != "ok" for r in rows))
            bar.update(1)
        if on_result:
            on_result(row, client)
    if bar:
        bar.close()
    return new


def summary_line(rows, new):
    """What a sweep did: "9 cases, 3 run now (2 parameters changed; 1 new), 6 skipped (key unchanged), 8 ok,
    1 failed"."""
    reasons = collections.Counter(r["reason"] for r in new)
    why = "; ".join(f"{n} {reason}" for reason, n in reasons.most_common())
    bad = sum(r["status"] != "ok" for r in rows)
    return (f"{len(rows)} cases, {len(new)} run now{f' ({why})' if why else ''}, {len(rows) - len(new)} skipped "
            f"({SKIPPED}), {len(rows) - bad} ok, {bad} failed")


def axis_label(study, name):
    """A parameter's or metric's name with its unit: "G1.E [Pa]", "settle [s]"; the name alone without one."""
    unit = study.units.get(name, "")
    return f"{name} [{unit}]" if unit else name


def summary_figure(rows, study, path):
    """Each metric against each swept parameter, one scatter per pair; failed cases as crosses at the bottom."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    labels = [f"{k[0]}.{k[1]}" for k in study.parameters]
    names = list(study.metrics)
    fig, axes = plt.subplots(len(names), len(labels), figsize=(3.2 * len(labels) + 0.8, 2.6 * len(names) + 0.6),
                             squeeze=False)
    ok = [r for r in rows if r["status"] == "ok"]
    bad = [r for r in rows if r["status"] != "ok"]
    for i, name in enumerate(names):
        for j, label in enumerate(labels):
            ax = axes[i, j]
            ax.plot([r[label] for r in ok], [r[name] for r in ok], "o", ms=4, color="tab:blue")
            if bad and ok:
                low = min(r[name] for r in ok)
                ax.plot([r[label] for r in bad], [low] * len(bad), "x", color="tab:red", label="failed")
            if j == 0:
                ax.set_ylabel(axis_label(study, name))
            if i == len(names) - 1:
                ax.set_xlabel(axis_label(study, label))
            ax.grid(True, alpha=0.3)
            if len(set(r[label] for r in rows)) > 1 and min(r[label] for r in rows) > 0 and \
                    max(r[label] for r in rows) / min(r[label] for r in rows) > 20:
                ax.set_xscale("log")
    fig.suptitle(f"Study: {len(ok)} cases ok, {len(bad)} failed")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
