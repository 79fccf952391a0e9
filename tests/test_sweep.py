"""Parameter studies on Dask: the same metrics as the cases run one by one, a killed worker loses no case,
a rerun resumes, bad studies stop before any case runs."""
import os
import signal

import numpy as np
import pytest

from conftest import ROOT
from hydrocosim.cli import main
from hydrocosim.scenario import load_scenario
from hydrocosim.study import load_study, metric
from hydrocosim.sweep import connect, fmu_bundle, read_table, run_case, sweep

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

STUDY = """
[study]
method = "grid"
[study.parameters]
"program.U" = { values = [0.8e-6, 1.2e-6] }
"G1.E" = { values = [1.0e9, 1.6e9] }
"arm.m[3]" = { range = [5.0, 7.0], count = 2 }
[study.metrics]
dq1 = { variable = "arm.q[1]", reduce = "change" }
p1_peak = { variable = "G1.p1", reduce = "max" }
q2_mid = { variable = "arm.q[2]", at = 0.15 }
"""


def study_file(tmp_path, study=STUDY, stop=0.3):
    text = (ROOT / "scenarios" / "seed_three_link.toml").read_text().replace("stop_time = 4.0", f"stop_time = {stop}")
    path = tmp_path / "study.toml"
    path.write_text(text + study)
    return path


@pytest.fixture(scope="module")
def serial(tmp_path_factory, fmu_dir):
    """The 8 cases run one by one in this process."""
    path = study_file(tmp_path_factory.mktemp("serial"))
    sc = load_scenario(path)
    st = load_study(sc)
    bundle = fmu_bundle(sc, fmu_dir)
    return path, st, [run_case(sc, i, values, st.metrics, bundle) for i, values in enumerate(st.cases)]


def test_study_cases_and_metrics(serial):
    path, st, rows = serial
    assert len(st.cases) == 8 and len({tuple(c.values()) for c in st.cases}) == 8
    assert all(r["status"] == "ok" for r in rows)
    assert len({round(r["p1_peak"], 3) for r in rows}) > 1  # the parameters matter
    big = [r for r in rows if r["program.U"] == 1.2e-6]
    small = [r for r in rows if r["program.U"] == 0.8e-6]
    assert min(r["dq1"] for r in big) > max(r["dq1"] for r in small)  # a wider valve moves the arm further


def test_metric_reductions():
    class R:
        time = np.linspace(0.0, 1.0, 11)
        data = {"x": np.array([0.0, 0.5, 1.2, 0.9, 1.05, 0.98, 1.01, 1.0, 1.0, 1.0, 1.0])}

        def __getitem__(self, name):
            return self.data[name]
    r = R()
    assert metric(r, {"variable": "x", "reduce": "max"}) == 1.2
    assert metric(r, {"variable": "x", "reduce": "change"}) == 1.0
    assert metric(r, {"variable": "x", "at": 0.15}) == pytest.approx(0.85)
    assert metric(r, {"variable": "x", "reduce": "settling_time", "band": 0.03}) == pytest.approx(0.5)
    assert metric(r, {"variable": "x", "reduce": "settling_time", "band": 0.005}) == pytest.approx(0.7)


def test_sweep_on_a_local_cluster_matches_the_serial_cases(tmp_path, serial, fmu_dir):
    path, st, expected = serial
    seen = []

    def check_loopback(row, client):
        seen.append(client.scheduler.address)
    rows, new = sweep(load_scenario(path), st, tmp_path / "out", workers=2, fmu_dir=fmu_dir, progress=False,
                      on_result=check_loopback)
    assert len(new) == 8 and seen[0].startswith("tcp://127.0.0.1:")
    table = sorted(read_table(tmp_path / "out" / "study.parquet"), key=lambda r: r["case"])
    for got, want in zip(table, expected):
        for key in ("case", "program.U", "G1.E", "arm.m[3]", "dq1", "p1_peak", "q2_mid", "status"):
            assert got[key] == want[key], key
    # a rerun resumes: nothing left to run
    again, new = sweep(load_scenario(path), st, tmp_path / "out", workers=2, fmu_dir=fmu_dir, progress=False)
    assert new == [] and len(again) == 8


def test_a_killed_worker_loses_no_case(tmp_path, serial, fmu_dir):
    """After the first finished case a worker that is running a case is killed (SIGKILL): Dask reruns its
    case elsewhere, every case finishes once, with the serial metrics."""
    path, st, expected = serial
    killed = []

    def kill_a_busy_worker(row, client):
        if killed:
            return
        pids = client.run(os.getpid)
        busy = [addr for addr, keys in client.processing().items() if keys]
        if busy:
            os.kill(pids[busy[0]], signal.SIGKILL)
            killed.append(busy[0])
    rows, new = sweep(load_scenario(path), st, tmp_path / "out", workers=2, fmu_dir=fmu_dir, progress=False,
                      on_result=kill_a_busy_worker)
    assert killed
    table = sorted(read_table(tmp_path / "out" / "study.parquet"), key=lambda r: r["case"])
    assert [r["case"] for r in table] == list(range(8))
    assert all(r["status"] == "ok" for r in table)
    assert [r["p1_peak"] for r in table] == [r["p1_peak"] for r in expected]


def test_failed_case_does_not_stop_the_others(tmp_path, fmu_dir):
    """A case whose value the model refuses (a negative mass) is recorded as invalid; the rest run."""
    study = STUDY.replace('"arm.m[3]" = { range = [5.0, 7.0], count = 2 }', '"arm.m[3]" = { values = [-1.0, 6.0] }')
    path = study_file(tmp_path, study, stop=0.2)
    out = tmp_path / "out"
    code = main(["sweep", str(path), "--out", str(out), "--no-progress", "--fmu-dir", str(fmu_dir)])
    rows = read_table(out / "study.parquet")
    assert code == 1 and len(rows) == 8
    assert sorted(r["status"] for r in rows) == ["invalid"] * 4 + ["ok"] * 4
    assert all("arm.m[3]" in r["error"] for r in rows if r["status"] == "invalid")
    assert (out / "summary.png").stat().st_size > 5000


@pytest.mark.parametrize("study,key", [
    (STUDY.replace('"G1.E"', '"G1.E_bulk"'), "G1.E_bulk"),
    (STUDY.replace('"G1.E"', '"G9.E"'), "G9.E"),
    (STUDY.replace("range = [5.0, 7.0]", "range = [7.0, 5.0]"), "range"),
    (STUDY.replace("values = [1.0e9, 1.6e9]", "values = []"), "values"),
    (STUDY.replace('method = "grid"', 'method = "random"\nsamples = 0'), "study.samples"),
    (STUDY.replace('method = "grid"', 'method = "random"\nsamples = "3"'), "study.samples"),
    (STUDY.replace('method = "grid"', 'method = "random"\nsamples = 4').replace(
        '{ range = [5.0, 7.0], count = 2 }', '{ distribution = "normal", mean = 6.0 }'), "std"),
    (STUDY.replace('variable = "G1.p1"', 'variable = "G1.p7"'), "study.metrics.p1_peak.variable"),
])
def test_bad_study_stops_before_any_case(tmp_path, capsys, study, key):
    if "random" in study:
        study = study.replace('{ values = [0.8e-6, 1.2e-6] }',
                              '{ distribution = "uniform", low = 0.8e-6, high = 1.2e-6 }')
        study = study.replace('{ values = [1.0e9, 1.6e9] }', '{ distribution = "log-uniform", low = 1e9, high = 2e9 }')
        study = study.replace('{ range = [5.0, 7.0], count = 2 }', '{ distribution = "normal", mean = 6.0, std = 0.3 }')
    path = study_file(tmp_path, study)
    out = tmp_path / "out"
    code = main(["sweep", str(path), "--out", str(out), "--no-progress", "--fmu-dir", str(tmp_path / "fmus")])
    err = capsys.readouterr().err
    assert code == 2 and key in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_a_scheduler_that_does_not_answer(tmp_path, capsys, fmu_dir):
    path = study_file(tmp_path)
    code = main(["sweep", str(path), "--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path / "out"),
                 "--no-progress", "--fmu-dir", str(fmu_dir)])
    err = capsys.readouterr().err
    assert code == 2 and "--scheduler tcp://127.0.0.1:9" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_random_sampling_is_seeded_and_within_its_distributions(tmp_path):
    study = STUDY.replace('method = "grid"', 'method = "random"\nsamples = 200\nseed = 7')
    study = study.replace('{ values = [0.8e-6, 1.2e-6] }', '{ distribution = "uniform", low = 0.8e-6, high = 1.2e-6 }')
    study = study.replace('{ values = [1.0e9, 1.6e9] }', '{ distribution = "log-uniform", low = 1e9, high = 2e9 }')
    study = study.replace('{ range = [5.0, 7.0], count = 2 }', '{ distribution = "normal", mean = 6.0, std = 0.3 }')
    path = study_file(tmp_path, study)
    a, b = load_study(load_scenario(path)), load_study(load_scenario(path))
    assert a.cases == b.cases and len(a.cases) == 200
    u = np.array([c[("program", "U")] for c in a.cases])
    e = np.array([c[("G1", "E")] for c in a.cases])
    m = np.array([c[("arm", "m[3]")] for c in a.cases])
    assert 0.8e-6 <= u.min() and u.max() <= 1.2e-6 and 1e9 <= e.min() and e.max() <= 2e9
    assert abs(np.mean(np.log(e)) - np.log(np.sqrt(2) * 1e9)) < 0.05  # log-uniform: mean of log at the middle
    assert abs(m.mean() - 6.0) < 0.1 and abs(m.std() - 0.3) < 0.06


def test_connect_embedded_cluster_is_loopback_only():
    client, cluster = connect(workers=1)
    try:
        assert client.scheduler.address.startswith("tcp://127.0.0.1:")
        assert all(addr.startswith("tcp://127.0.0.1:") for addr in client.scheduler_info()["workers"])
    finally:
        client.close()
        cluster.close()
