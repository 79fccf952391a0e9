"""Run a study's cases on dask.distributed: an embedded LocalCluster listening on loopback by default,
or an existing scheduler given by its address. Cases run in worker processes (pythonfmu FMUs share one
interpreter and its lock, so threads would not help); each worker unpacks the FMUs once and reuses them.
Results go to one Parquet table, rewritten atomically after every finished case, so that a rerun
resumes where a sweep stopped."""
import hashlib
import logging
import os
import tempfile
import time
from pathlib import Path

from .build import DEFAULT_FMU_DIR, fmu_paths
from .errors import InputError, SimulationError
from .study import case_scenario, metric

FINISHED = ("ok", "failed", "invalid")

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
        results = co_simulate(sc, fmus, archives={path: archive for path, archive in loaded.values()})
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
        pq.write_table(pa.Table.from_pylist(sorted(rows, key=lambda r: r["case"])), tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def connect(scheduler=None, workers=2):
    """(client, cluster or None): a client of the scheduler at `scheduler`, or of an embedded LocalCluster
    of `workers` single-threaded processes on 127.0.0.1."""
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            return Client(scheduler, timeout="5s"), None
        except (OSError, TimeoutError, ValueError) as error:
            raise InputError(f"--scheduler {scheduler}: no Dask scheduler answers there ({error})") from None
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                           dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster), cluster


def sweep(scenario, study, out_dir, scheduler=None, workers=2, fmu_dir=DEFAULT_FMU_DIR, progress=True,
          on_result=None):
    """Run the study's cases not yet in out_dir/study.parquet; returns (all rows, rows run now)."""
    table = Path(out_dir) / "study.parquet"
    labels = [f"{k[0]}.{k[1]}" for k in study.parameters]
    previous = {r["case"]: r for r in read_table(table)}
    rows, todo = [], []
    for i, values in enumerate(study.cases):
        old = previous.get(i)
        if old and old["status"] in FINISHED and all(old.get(lab) == values[k] for lab, k in zip(labels, values)):
            rows.append(old)
        else:
            todo.append((i, values))
    if not todo:
        return rows, []
    bundle = fmu_bundle(scenario, fmu_dir)
    client, cluster = connect(scheduler, workers)
    new = []
    try:
        from distributed import as_completed
        shared = client.scatter(bundle, broadcast=True)
        futures = [client.submit(run_case, scenario, i, values, study.metrics, shared, pure=False,
                                 key=f"hydrocosim-case-{i}-{os.getpid()}-{time.time_ns()}") for i, values in todo]
        bar = None
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=len(study.cases), initial=len(rows), unit="case", desc="sweep")
        for future in as_completed(futures):
            row = future.result()
            new.append(row)
            rows.append(row)
            write_table(rows, table)
            if bar:
                bad = sum(r["status"] != "ok" for r in rows)
                bar.set_postfix(failed=bad)
                bar.update(1)
            if on_result:
                on_result(row, client)
        if bar:
            bar.close()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return rows, new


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
                ax.set_ylabel(name)
            if i == len(names) - 1:
                ax.set_xlabel(label)
            ax.grid(True, alpha=0.3)
            if len(set(r[label] for r in rows)) > 1 and min(r[label] for r in rows) > 0 and \
                    max(r[label] for r in rows) / min(r[label] for r in rows) > 20:
                ax.set_xscale("log")
    fig.suptitle(f"Study: {len(ok)} cases ok, {len(bad)} failed")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
