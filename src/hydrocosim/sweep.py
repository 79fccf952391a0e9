"""Run a study's cases on dask.distributed: an embedded LocalCluster listening on loopback by default,
or an existing scheduler given by its address. Cases run in worker processes (pythonfmu FMUs share one
interpreter and its lock, so threads would not help); each worker unpacks the FMUs once and reuses them.
Results go to one Parquet table, rewritten atomically after every finished case, so that a rerun
resumes where a sweep stopped: each case is keyed by a digest of what determines its result (the loaded
scenario, the FMU files, its parameter values, the metric definitions) and runs again when its key changed."""
import atexit
import collections
import contextlib
import dataclasses
import hashlib
import json
import logging
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

from .build import DEFAULT_FMU_DIR, fmu_paths
from .errors import InputError, SimulationError
from .results import replaced_atomically
from .study import case_scenario, metric

# the parts of a case's key, each with the reason a case reruns when it changes
KEY_PARTS = {"parameters_key": "parameters", "scenario_key": "scenario", "fmu_key": "FMUs", "metrics_key": "metrics"}
SKIPPED = "key unchanged"
SCENARIO_SKIP = ("path", "description", "reference", "variables")

# per worker process: the FMU files of a sweep unpacked once (digest -> {file name: (path, FmuArchive)})
_WORKER_FMUS = {}
# how often a sweep re-sends the FMU files and resubmits its unfinished cases after losing every worker
MAX_LOSSES = 3
TABLE_ADVICE = "move it aside, or run with --restart to start over"
ROWS_DIGEST = b"hydrocosim.rows_sha256"  # in study.parquet's metadata: a change that page checksums do not see


class Interrupted(KeyboardInterrupt):
    """A sweep stopped by SIGINT or SIGTERM: how many of its cases are saved in its table."""

    def __init__(self, saved, total, table):
        super().__init__(saved, total, table)
        self.saved, self.total, self.table = saved, total, table

    def __str__(self):
        if not self.saved:
            return f"interrupted: 0 of {self.total} cases finished, nothing saved; run again to start"
        return f"interrupted: {self.saved} of {self.total} cases saved in {self.table}; run again to resume"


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


def _archives(files, root=None):
    """The bundle's FMUs on this worker, unpacked on first use: {file name: (path, FmuArchive)}. Their files and
    the FmuArchives' unpacked folders go into one folder under `root` (the sweep's temporary folder, which the
    sweep's process removes on every exit path, a killed worker's included) when this machine has it, else
    under the temporary directory, removed when the worker's process exits."""
    from .fmi2 import FmuArchive
    digest = hashlib.sha256(b"".join(hashlib.sha256(data).digest() for _, data in sorted(files.items()))).hexdigest()
    cached = _WORKER_FMUS.get(digest)
    if cached is None or not all(path.is_file() for path, _ in cached.values()):  # gone with an earlier sweep's root
        folder = Path(tempfile.mkdtemp(prefix="hydrocosim_sweep_", dir=root if root and os.path.isdir(root) else None))
        atexit.register(shutil.rmtree, folder, True)
        saved, tempfile.tempdir = tempfile.tempdir, str(folder)  # FmuArchive unpacks under tempfile's directory
        try:
            loaded = {}
            for name, data in files.items():
                path = folder / name
                path.write_bytes(data)
                loaded[name] = (path, FmuArchive(path))
        finally:
            tempfile.tempdir = saved
        _WORKER_FMUS[digest] = loaded
    return _WORKER_FMUS[digest]


def dask_setup(worker):
    """Preload of the embedded cluster's workers: they ignore SIGINT, so that Ctrl-C (sent to the whole process
    group) stops the sweep's process alone, which then closes the cluster, instead of printing each worker's
    traceback; and they log critical errors only, not the lost connection to a scheduler that closes first
    (what goes wrong with a case is in its row, a lost worker is handled by the sweep's process)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.getLogger("distributed").setLevel(logging.CRITICAL)


def _row(index, values, metrics, status="ok", error=""):
    """A case's row before its run: its parameters, NaN metrics."""
    return {"case": index, **{f"{k[0]}.{k[1]}": v for k, v in values.items()},
            **{name: float("nan") for name in metrics}, "status": status, "error": error, "wall_time": 0.0}


def run_case(scenario, index, values, metrics, bundle, root=None):
    """One case: the scenario with `values`, co-simulated; a row of parameters, metrics, status, error."""
    from .master import co_simulate
    files, placement = bundle
    row = _row(index, values, metrics)
    t0 = time.perf_counter()
    try:
        sc = case_scenario(scenario, values)
        # a case keeps its metrics only: what no metric reads is neither got from the FMUs nor computed in them
        sc.record = list(dict.fromkeys(tuple(spec["variable"].split(".", 1)) for spec in metrics.values()))
        loaded = _archives(files, root)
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
    """The rows of a sweep's Parquet table, [] if there is none; InputError naming the file and what to do when
    it is not a readable study table (truncated, emptied, corrupted: a page checksum or the footer that fails)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    path = Path(path)
    if not path.exists():
        return []
    if not path.is_file():
        raise InputError(f"{path}: not a file, where the study table goes; {TABLE_ADVICE}")
    try:
        table = pq.read_table(path, page_checksum_verification=True)
        rows = table.to_pylist()
    except (pa.ArrowException, OSError, ValueError) as error:
        reason = (getattr(error, "strerror", None) or str(error) or type(error).__name__).strip().splitlines()[0]
        raise InputError(f"{path}: not a readable study table ({reason}); {TABLE_ADVICE}") from None
    missing = [c for c in ("case", "status") if c not in table.column_names]
    if missing:
        raise InputError(f"{path}: not a study table (no column {missing[0]!r}); {TABLE_ADVICE}")
    stored = (table.schema.metadata or {}).get(ROWS_DIGEST)
    if stored is not None and stored != _rows_digest(rows):  # none in a table of a version before it
        raise InputError(f"{path}: corrupt study table (its rows do not match their checksum); {TABLE_ADVICE}")
    return rows


def _rows_digest(rows):
    """SHA-256 of the rows as JSON: what write_table stores in the table's metadata and read_table checks."""
    return hashlib.sha256(json.dumps(rows, sort_keys=True, default=str).encode()).hexdigest().encode()


def write_table(rows, path):
    """All rows, sorted by case, to Parquet: a temporary file renamed over the old table."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    columns = list(dict.fromkeys(c for r in rows for c in r))  # every row the same columns, in order
    rows = [{c: r.get(c) for c in columns} for r in sorted(rows, key=lambda r: r["case"])]
    data = pa.Table.from_pylist(rows)
    data = data.replace_schema_metadata({**(data.schema.metadata or {}), ROWS_DIGEST: _rows_digest(rows)})
    with replaced_atomically(path) as tmp:
        pq.write_table(data, tmp, write_page_checksum=True)
    return path


def connect(scheduler=None, workers=2, dashboard=False, local_directory=None):
    """(client, cluster or None): a client of the scheduler at `scheduler`, or of an embedded LocalCluster
    of `workers` single-threaded processes on 127.0.0.1 (its dashboard on a free port there with `dashboard`),
    their scratch space in `local_directory`, each ignoring SIGINT (dask_setup)."""
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            return Client(scheduler, timeout="5s"), None
        except (OSError, TimeoutError, ValueError) as error:
            raise InputError(f"--scheduler {scheduler}: no Dask scheduler answers there ({error})") from None
    import dask
    # the scheduler's and the nannies' scratch space (dask-scratch-space) as well, not in the temporary directory
    with dask.config.set({"temporary-directory": local_directory}) if local_directory else contextlib.nullcontext():
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                               dashboard_address="127.0.0.1:0" if dashboard else None, silence_logs=logging.ERROR,
                               local_directory=local_directory, preload=[__name__],
                               # without a dashboard the scheduler still serves its health routes: on a free
                               # port, not on 8787 with a warning when another cluster has it
                               scheduler_kwargs=None if dashboard else {"dashboard_address": "127.0.0.1:0"})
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
          on_result=None, dashboard=False, restart=False, max_losses=MAX_LOSSES):
    """Run the study's cases whose key is not in out_dir/study.parquet with status ok (with `restart`: every
    case, the table replaced); returns (all rows, rows run now). Every row has its key, its parts and the reason
    it ran (or SKIPPED). Interrupted (SIGINT; SIGTERM within signals_as_interrupt) it raises Interrupted, with
    the finished cases saved; the workers' temporary folders are removed on every exit path."""
    if dashboard:
        _dashboard_check(scheduler)
    table = Path(out_dir) / "study.parquet"
    bundle = fmu_bundle(scenario, fmu_dir)
    keys = case_keys(scenario, study, bundle)
    rows, todo = plan(keys, [] if restart else read_table(table))
    if not todo:
        write_table(rows, table)
        if dashboard:
            print("dashboard: not started, no case to run", flush=True)
        return rows, []
    state = {"saved": len(rows)}  # rows kept are in the table already (or, with restart, none)
    root = tempfile.mkdtemp(prefix="hydrocosim_sweep_")  # the workers' FMU folders and Dask's scratch space
    client = cluster = None
    try:
        client, cluster = connect(scheduler, workers, dashboard, local_directory=root)
        if dashboard:
            print(f"dashboard: {cluster.dashboard_link}", flush=True)
        with _without_lost_data_errors():
            new = _run(client, scenario, study, bundle, [(i, study.cases[i], keys[i], why) for i, why in todo],
                       rows, table, progress, on_result, root, state, max_losses)
    except KeyboardInterrupt:
        _close(client, cluster, root)
        raise Interrupted(_saved(table, keys, state), len(study.cases), table) from None
    except BaseException:
        _close(client, cluster, root)
        raise
    _close(client, cluster, root, quiet=False)
    return rows, new


class _LostDataFilter(logging.Filter):
    def filter(self, record):
        message = record.getMessage()
        return "lose scattered data" not in message and "Couldn't gather keys" not in message


@contextlib.contextmanager
def _without_lost_data_errors():
    """Without the scheduler's errors that the scattered data "can't be recovered" and that the results of the
    cases lost with it cannot be gathered: the sweep sends the data again and resubmits those cases."""
    log, drop = logging.getLogger("distributed.scheduler"), _LostDataFilter()
    log.addFilter(drop)
    try:
        yield
    finally:
        log.removeFilter(drop)


def _saved(table, keys, state):
    """How many of the study's cases the table holds (an interrupt may come between its rewrite and the count)."""
    try:
        current = {parts["key"] for parts in keys}
        return len({r["key"] for r in read_table(table) if r.get("key") in current})
    except (InputError, KeyboardInterrupt):
        return state["saved"]


def _close(client, cluster, root, quiet=True):
    """Close the client and the embedded cluster (Dask's logging silenced when the sweep stops early), remove the
    sweep's temporary folder; a second Ctrl-C cuts a step short, not the removal of the folder."""
    distributed_log = logging.getLogger("distributed")
    level = distributed_log.level
    if quiet:
        distributed_log.setLevel(logging.CRITICAL + 1)
    try:
        for close in (client, cluster):
            if close is not None:
                with contextlib.suppress(KeyboardInterrupt, Exception):
                    close.close()
    finally:
        shutil.rmtree(root, ignore_errors=True)
        distributed_log.setLevel(level)


@contextlib.contextmanager
def signals_as_interrupt():
    """SIGTERM raises KeyboardInterrupt in the main thread as SIGINT does, until the block ends (the handlers
    before it restored); yields a list that gets the number of each signal received (nothing in another thread)."""
    received = []
    if threading.current_thread() is not threading.main_thread():
        yield received
        return

    def interrupt(signum, frame):
        received.append(signum)
        raise KeyboardInterrupt
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    signal.signal(signal.SIGTERM, interrupt)
    if before[signal.SIGINT] is signal.default_int_handler:
        signal.signal(signal.SIGINT, interrupt)
    try:
        yield received
    finally:
        for sig, handler in before.items():
            signal.signal(sig, handler)


def _run(client, scenario, study, bundle, todo, rows, table, progress, on_result, root, state, max_losses):
    """Submit the cases of `todo`, append each finished row to `rows` and rewrite the table; the rows run now.
    When the cluster loses every worker, and with them the scattered FMU files, the files are sent again and the
    unfinished cases resubmitted, up to `max_losses` times; then SimulationError, the finished rows saved."""
    from concurrent.futures import CancelledError

    from distributed import KilledWorker, as_completed
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(study.cases), initial=len(rows), unit="case", desc="sweep")
    new, losses = [], 0
    try:
        while todo:
            if losses:
                try:
                    client.wait_for_workers(1, timeout=60)
                except TimeoutError:
                    raise SimulationError(_lost_message(losses, state, study, table, "; no worker came back")) from None
            shared = client.scatter(bundle, broadcast=True, hash=False)  # new keys: the lost ones are forgotten
            futures = {client.submit(run_case, scenario, i, values, study.metrics, shared, root, pure=False,
                                     key=f"hydrocosim-case-{i}-{os.getpid()}-{time.time_ns()}"): (i, values, parts, why)
                       for i, values, parts, why in todo}
            unfinished = []
            for future in as_completed(futures):
                i, values, parts, why = futures[future]
                try:
                    result = future.result()
                except CancelledError:  # lost with the scattered FMU files when every worker died
                    unfinished.append((i, values, parts, why))
                    continue
                except KilledWorker:  # the case took down every worker that ran it
                    result = _row(i, values, study.metrics, "failed",
                                  "its worker process died each time it ran it (killed, out of memory or a crash)")
                row = {**result, **parts, "reason": why}
                new.append(row)
                rows.append(row)
                write_table(rows, table)
                state["saved"] = len(rows)
                if bar:
                    bar.set_postfix(failed=sum(r["status"] != "ok" for r in rows))
                    bar.update(1)
                if on_result:
                    on_result(row, client)
            del shared, futures
            todo = sorted(unfinished, key=lambda case: case[0])
            if todo:
                losses += 1
                if losses > max_losses:
                    raise SimulationError(_lost_message(losses, state, study, table))
                print(f"hydrocosim: warning: all workers lost ({losses} of at most {max_losses} times): the FMUs "
                      f"are sent again and {len(todo)} unfinished cases resubmitted", file=sys.stderr, flush=True)
    finally:
        if bar:
            bar.close()
    return new


def _lost_message(losses, state, study, table, why=""):
    return (f"all workers lost {losses} times{why}; {state['saved']} of {len(study.cases)} cases are saved in "
            f"{table}; run again to resume")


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
