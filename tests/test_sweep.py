"""Parameter studies on Dask: the same metrics as the cases run one by one, a killed worker loses no case,
a rerun resumes, bad studies stop before any case runs."""
import os
import signal
import sys
from pathlib import Path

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


def test_a_case_recording_its_metrics_only_gives_the_metrics_of_the_full_run(serial, fmu_dir):
    """A case records only what its metrics read; every metric of the last case is the same, bit for bit, as
    from the scenario's full recording (every output got and computed each step)."""
    from hydrocosim.build import fmu_paths
    from hydrocosim.master import co_simulate
    from hydrocosim.study import case_scenario
    path, st, rows = serial
    sc = case_scenario(load_scenario(path), st.cases[-1])
    assert len(sc.record) > len(st.metrics)
    full = co_simulate(sc, fmu_paths(sc, fmu_dir), notify=lambda message: None)
    assert all(rows[-1][name] == metric(full, spec) for name, spec in st.metrics.items())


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


# -- resume by key, units, output folder, dashboard, messages ------------------------------------------

TINY = """
[study]
[study.parameters]
"program.U" = { values = [0.8e-6, 1.2e-6] }
[study.metrics]
dq1 = { variable = "arm.q[1]", reduce = "change" }
"""


def sweep_cli(path, fmu_dir, *extra):
    return main(["sweep", str(path), "--no-progress", "--no-plots", "--workers", "1", "--fmu-dir", str(fmu_dir),
                 *extra])


def test_a_rerun_reruns_the_cases_whose_key_changed_and_says_why(tmp_path, capsys, fmu_dir):
    """The issue's sequence on 2 cases: a changed stop time reruns them (it reused the old metrics), an added
    metric reruns them (it crashed with a KeyError), an unchanged study skips them."""
    path = study_file(tmp_path, TINY, stop=0.1)
    out = tmp_path / "out"
    assert sweep_cli(path, fmu_dir, "--out", str(out)) == 0
    first = read_table(out / "study.parquet")
    path.write_text(path.read_text().replace("stop_time = 0.1", "stop_time = 0.2"))
    assert sweep_cli(path, fmu_dir, "--out", str(out)) == 0
    second = read_table(out / "study.parquet")
    assert all(b["dq1"] > 1.5 * a["dq1"] > 0 for a, b in zip(first, second))  # 0.2 s moves the arm further
    printed = capsys.readouterr().out.splitlines()
    assert "2 cases, 2 run now (2 new), 0 skipped" in printed[0]
    assert "2 cases, 2 run now (2 scenario changed), 0 skipped" in printed[1]
    assert [r["reason"] for r in first] == ["new", "new"] and all(len(r["key"]) == 64 for r in first)
    assert [r["reason"] for r in second] == ["scenario changed"] * 2

    path.write_text(path.read_text() + 'q2_final = { variable = "arm.q[2]", reduce = "final" }\n')
    assert main(["sweep", str(path), "--no-progress", "--workers", "1", "--fmu-dir", str(fmu_dir),
                 "--out", str(out)]) == 0
    third = read_table(out / "study.parquet")
    assert all(np.isfinite(r["q2_final"]) for r in third) and (out / "summary.png").is_file()
    assert "2 run now (2 metrics changed), 0 skipped" in capsys.readouterr().out

    assert sweep_cli(path, fmu_dir, "--out", str(out)) == 0
    assert "2 cases, 0 run now, 2 skipped (key unchanged), 2 ok" in capsys.readouterr().out
    fourth = read_table(out / "study.parquet")
    assert [r["reason"] for r in fourth] == ["key unchanged"] * 2
    assert [(r["key"], r["dq1"]) for r in fourth] == [(r["key"], r["dq1"]) for r in third]


def test_the_default_folder_does_not_double_the_study_suffix(tmp_path, monkeypatch, fmu_dir):
    monkeypatch.chdir(tmp_path)
    path = study_file(tmp_path, TINY.replace("0.8e-6, 1.2e-6", "1.0e-6"), stop=0.05)
    assert sweep_cli(path.rename(tmp_path / "one_study.toml"), fmu_dir) == 0
    assert (tmp_path / "results" / "one_study" / "study.parquet").is_file()
    assert not (tmp_path / "results" / "one_study_study").exists()
    from hydrocosim.sweep import default_out_dir
    assert default_out_dir("scenarios/seed_study.toml") == Path("results/seed_study")
    assert default_out_dir("scenarios/arm.toml") == Path("results/arm_study")  # not run's results/arm


def test_the_key_covers_overrides_and_fmu_files_not_the_base_value_of_a_swept_parameter(tmp_path, fmu_dir):
    import shutil
    import zipfile

    from hydrocosim.sweep import case_keys
    path = study_file(tmp_path, TINY.replace('"program.U"', '"G1.E"').replace("0.8e-6, 1.2e-6", "1.0e9, 1.6e9"))

    def keys(fmus=fmu_dir, **overrides):
        sc = load_scenario(path, **overrides)
        return case_keys(sc, load_study(sc), fmu_bundle(sc, fmus))
    base = keys()
    assert len({k["key"] for k in base}) == 2 and len({k["parameters_key"] for k in base}) == 2
    shorter = keys(stop_time=0.2)  # an override of the file's setting, as a command-line option makes it
    assert [k["scenario_key"] != b["scenario_key"] for k, b in zip(shorter, base)] == [True, True]
    assert [k["parameters_key"] for k in shorter] == [b["parameters_key"] for b in base]
    text = path.read_text()
    path.write_text(text.replace("E = 1.3e9", "E = 1.4e9", 1))  # G1's E, swept: each case sets its own
    assert keys() == base
    path.write_text(text.replace("E = 1.3e9", "E = 1.4e9", 2).replace("E = 1.4e9", "E = 1.3e9", 1))  # G2's E
    assert keys()[0]["scenario_key"] != base[0]["scenario_key"]
    path.write_text(text)
    copy = tmp_path / "fmus"
    shutil.copytree(fmu_dir, copy)
    with zipfile.ZipFile(copy / "Mechanism3.fmu", "a") as archive:  # other bytes, the same (working) FMU
        archive.comment = b"rebuilt"
    changed = keys(copy)
    assert changed[0]["fmu_key"] != base[0]["fmu_key"] and changed[0]["key"] != base[0]["key"]
    assert {p: changed[0][p] for p in ("scenario_key", "parameters_key", "metrics_key")} == \
        {p: base[0][p] for p in ("scenario_key", "parameters_key", "metrics_key")}


def test_plan_skips_matching_keys_and_names_each_reason():
    from hydrocosim.sweep import plan

    def parts(case, **changed):
        p = {"scenario_key": "s", "fmu_key": "f", "parameters_key": f"p{case}", "metrics_key": "m", **changed}
        return {"key": "|".join(p[k] for k in ("parameters_key", "scenario_key", "fmu_key", "metrics_key")), **p}
    previous = [{"case": 0, "status": "ok", **parts(0)},
                {"case": 1, "status": "ok", **parts(1)},      # now case 5: the grid grew in front of it
                {"case": 2, "status": "failed", **parts(2)},
                {"case": 3, "status": "ok", **parts(3)},
                {"case": 4, "status": "ok", "program.U": 1e-6, "dq1": 0.1}]  # a table of an older version
    now = [parts(0), parts(9), parts(2), parts(3, fmu_key="f2", metrics_key="m2"), parts(4), parts(1), parts(6)]
    kept, todo = plan(now, previous)
    assert [(r["case"], r["reason"]) for r in kept] == [(0, "key unchanged"), (5, "key unchanged")]
    assert todo == [(1, "parameters changed"), (2, "failed before"), (3, "FMUs, metrics changed"),
                    (4, "without key (older table)"), (6, "new")]
    assert plan(now, []) == ([], [(i, "new") for i in range(7)])


def test_summary_axes_carry_units(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from hydrocosim.sweep import summary_figure
    study = STUDY + 'settle = { variable = "arm.q[1]", reduce = "settling_time", band = 0.05 }\n'
    st = load_study(load_scenario(study_file(tmp_path, study)))
    rows = [{"case": i, **{f"{k[0]}.{k[1]}": v for k, v in c.items()}, "dq1": 0.1 * i, "p1_peak": 1e6 + i,
             "q2_mid": -0.5, "settle": 0.1, "status": "ok"} for i, c in enumerate(st.cases)]
    figures = []
    monkeypatch.setattr(plt, "close", figures.append)
    summary_figure(rows, st, tmp_path / "summary.png")
    monkeypatch.undo()
    axes = figures[0].axes
    plt.close(figures[0])
    assert [a.get_ylabel() for a in axes[::3]] == ["dq1 [rad]", "p1_peak [Pa]", "q2_mid [rad]", "settle [s]"]
    assert [a.get_xlabel() for a in axes[-3:]] == ["program.U [m2]", "G1.E [Pa]", "arm.m[3] [kg]"]


@pytest.mark.parametrize("extra,says", [([], "pip install bokeh"),
                                        (["--scheduler", "tcp://127.0.0.1:9"], "--dashboard-address")])
def test_dashboard_without_bokeh_or_with_a_scheduler_is_refused_before_anything_runs(
        tmp_path, capsys, monkeypatch, extra, says):
    monkeypatch.setitem(sys.modules, "bokeh", None)  # as where bokeh is not installed
    out = tmp_path / "out"
    code = sweep_cli(study_file(tmp_path, TINY), tmp_path / "fmus", "--dashboard", "--out", str(out), *extra)
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith("hydrocosim: error: --dashboard: ") and says in err, err
    assert not out.exists() and not (tmp_path / "fmus").exists()


def test_dashboard_is_served_on_loopback_while_the_cases_run(tmp_path, capsys, fmu_dir):
    pytest.importorskip("bokeh")
    from urllib.request import urlopen
    path = study_file(tmp_path, TINY.replace("0.8e-6, 1.2e-6", "1.0e-6"), stop=0.05)
    served = []

    def fetch(row, client):
        served.append((client.dashboard_link, urlopen(client.dashboard_link, timeout=10).status))
    sc = load_scenario(path)
    sweep(sc, load_study(sc), tmp_path / "out", workers=1, fmu_dir=fmu_dir, progress=False, on_result=fetch,
          dashboard=True)
    link, status = served[0]
    assert link.startswith("http://127.0.0.1:") and status == 200
    assert f"dashboard: {link}" in capsys.readouterr().out


@pytest.mark.parametrize("change,key,says,not_says", [
    (lambda text: text.split("[study]")[0], "study", "see docs/studies.md", "hydrocosim.study"),
    (lambda text: text.replace('"G1.p1"', '"G1.p3"'), "study.metrics.p1_peak.variable",
     "instance G1 (HydraulicCylinder) has no variable 'p3'", "not recorded"),
    (lambda text: text + '[record]\nvariables = ["arm.q[1]", "G1.p1"]\n', "study.metrics.q2_mid.variable",
     "'arm.q[2]' is not recorded", "has no variable"),
])
def test_study_messages_point_to_the_docs_and_tell_a_missing_variable_from_an_unrecorded_one(
        tmp_path, capsys, change, key, says, not_says):
    path = study_file(tmp_path)
    path.write_text(change(path.read_text()))
    code = sweep_cli(path, tmp_path / "fmus", "--out", str(tmp_path / "out"))
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert f"{path}: {key}: " in err and says in err and not_says not in err, err
