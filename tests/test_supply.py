"""The flow-limited supply (issue 16, docs/supply.md): the HydraulicSupply FMU against closed forms (the relief
valve under blocked flow, the load-sensing margin, two consumers sharing a saturated pump through the valve's
edge equations), its fluid balance to round-off, the energy balance of both excavator scenarios on a shortened
span, bad parameters refused by the CLI (exit 2) and by the FMU (fmi2Error), and the co-simulation against the
monolithic reference. The bounds are measured values with the margin stated beside each."""
import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from scipy.optimize import brentq

from conftest import ROOT
from fmu_helpers import Single
from hydrocosim.build import build_fmu
from hydrocosim.cli import main
from hydrocosim.energy import supply_balance
from hydrocosim.master import co_simulate
from hydrocosim.physics import chambers, valve
from hydrocosim.plots import motion_demand
from hydrocosim.reference import solve_reference
from hydrocosim.results import read_csv
from hydrocosim.scenario import load_scenario

FIXED = ROOT / "scenarios" / "excavator_dig_cycle_fixed_pump.toml"
LOAD_SENSING = ROOT / "scenarios" / "excavator_dig_cycle_load_sensing.toml"
ACCUMULATOR = ROOT / "scenarios" / "excavator_dig_cycle_accumulator.toml"
DEFAULTS = {"D_pump": 1e-5, "n_pump": 25.0, "eta_v": 0.95, "G_relief": 1e-8, "p_relief": 1.5e6}


@pytest.fixture(scope="module")
def supply_fmu(fmu_dir):
    return build_fmu("HydraulicSupply", 3, fmu_dir)


def run_supply(path, parameters, consumers, t_end, h=1e-3):
    """The supply FMU alone, its consumers' inputs from consumers(p_s) -> {input: value} each step (Jacobi);
    returns the FMU's outputs at t_end as a dict."""
    names = ("p_s", "Q_pump", "Q_relief", "Q_consumers", "eps", "V_pump", "V_relief", "V_consumers", "V_stored",
             "E_pump", "E_relief", "E_consumers", "E_stored")
    with Single(path, parameters) as fmu:
        for _ in range(round(t_end / h)):
            fmu.set(consumers(fmu.get("p_s")))
            fmu.step(h)
        return dict(zip(names, fmu.get(*names)))


@pytest.mark.parametrize("accumulator", [{}, {"V_acc": 1e-3}], ids=["line", "with accumulator"])
def test_relief_valve_holds_its_cracking_pressure_under_blocked_flow(supply_fmu, accumulator):
    """No consumer draws: the whole pump flow crosses the relief valve, p = p_relief + Q_pump / G_relief, with
    or without a 1 l accumulator (pre-charged at 1 MPa: it takes 0.25 l, a second of the pump's flow)."""
    out = run_supply(supply_fmu, accumulator, lambda p: {}, 3.0)  # the line's C/G_relief is 0.077 s
    q_pump = DEFAULTS["D_pump"] * DEFAULTS["n_pump"] * DEFAULTS["eta_v"]
    p_closed = DEFAULTS["p_relief"] + q_pump / DEFAULTS["G_relief"]
    assert abs(out["p_s"] - p_closed) < 1e-6 * p_closed, (out["p_s"], p_closed)  # measured: equal
    assert out["Q_relief"] == pytest.approx(q_pump, rel=1e-6)  # measured: equal
    # fluid balance: pump = relief + consumers + stored, to round-off of the pump's volume
    balance = out["V_pump"] - out["V_relief"] - out["V_consumers"] - out["V_stored"]
    assert abs(balance) < 1e-12 * out["V_pump"], balance  # measured 5.5e-17 relative


def test_fluid_balance_to_round_off_with_varying_consumers(supply_fmu):
    """Consumers whose flows vary in time and with p_s (their conductances connected): the stored volume, the
    pump's, the relief's and the consumers' volumes, each a quadrature of the same flows, balance to round-off."""
    t = [0.0]

    def consumers(p):
        t[0] += 1e-3
        g = 1e-10 * (1.0 + math.sin(7.0 * t[0]))  # laminar consumers Q = g (p_s - 0.2 MPa), g varying
        return {"Q[1]": g * (p - 2e5), "Q[2]": 0.5 * g * (p - 2e5), "G[1]": g, "G[2]": 0.5 * g}
    out = run_supply(supply_fmu, {"p0": 1.4e6}, consumers, 2.0)
    assert out["V_consumers"] > 0.5 * out["V_pump"]  # the consumers took most of it
    balance = out["V_pump"] - out["V_relief"] - out["V_consumers"] - out["V_stored"]
    assert abs(balance) < 1e-12 * out["V_pump"], balance  # measured 3.6e-15 relative
    energy = out["E_pump"] - out["E_relief"] - out["E_consumers"] - out["E_stored"]
    # the stored energy is a closed form of p, the others quadratures: their difference is the integrator's
    # error at the line's tolerance (measured 3.0e-9 of the pump's energy)
    assert abs(energy) < 1e-7 * out["E_pump"], energy


def test_load_sensing_pump_holds_the_margin_above_the_highest_load(supply_fmu):
    """With load sensing, at a steady demand below full displacement the pump's control sets eps = demand / Q_max,
    so p_s = max p_LS + margin + band (1 - eps) (eqs. S2, S3), whatever the lower loads."""
    par = {"pump": 2, "load_sensing": 1, "margin": 3e5, "dp_band": 5e4, "p_comp": 1.4e6, "p0": 4e5}
    q_max = DEFAULTS["D_pump"] * DEFAULTS["n_pump"] * DEFAULTS["eta_v"]
    demand = 0.4 * q_max
    loads = {"p_LS[1]": 6e5, "p_LS[2]": 9e5, "p_LS[3]": 2e5}
    out = run_supply(supply_fmu, par, lambda p: dict(loads, **{"Q[1]": demand}), 1.0)
    eps = demand / q_max
    p_closed = max(loads.values()) + par["margin"] + par["dp_band"] * (1.0 - eps)
    assert out["eps"] == pytest.approx(eps, rel=1e-6)  # measured: equal
    assert abs(out["p_s"] - p_closed) < 1.0, (out["p_s"], p_closed)  # Pa; measured: equal
    assert out["Q_relief"] == 0.0


@pytest.mark.parametrize("pump", [{"pump": 1}, {"pump": 2}, {"pump": 2, "load_sensing": 1}],
                         ids=["fixed", "pressure-compensated", "load sensing"])
def test_the_power_limit_holds_the_shaft_power_whatever_the_pump(supply_fmu, pump):
    """A laminar consumer Q = g (p_s - 0.2 MPa) on a pump whose drive allows 150 W: at the steady state the shaft
    power (p_s - p_t) Q_pump / (eta_v eta_hm) is the limit, so p_s solves P eta_v eta_hm / (p_s - p_t) = g (p_s -
    0.2 MPa) (S3b), below the compensator's 1.4 MPa and the load-sensing setting (0.9 MPa + margin), and the limit
    is reported; without a limit the same pump delivers more and reports none."""
    g, p_load, limit, eta_hm = 2e-10, 2e5, 150.0, 0.9
    par = dict(pump, P_limit=limit, eta_hm=eta_hm, p0=4e5)

    def consumer(p):
        return {"Q[1]": g * (p - p_load), "G[1]": g, "p_LS[1]": 9e5}
    names = ("p_s", "Q_pump", "P_pump", "P_shaft", "power_limited", "eps", "V_pump", "V_relief", "V_consumers",
             "V_stored")
    with Single(supply_fmu, par) as fmu, Single(supply_fmu, dict(par, P_limit=0.0)) as free:
        for _ in range(1000):
            for unit in (fmu, free):
                unit.set(consumer(unit.get("p_s")))
                unit.step(1e-3)
            assert fmu.get("P_shaft") <= limit * (1.0 + 1e-12)
        out, unlimited = dict(zip(names, fmu.get(*names))), dict(zip(names, free.get(*names)))
    p_t, eta_v = 1e5, DEFAULTS["eta_v"]
    p_closed = brentq(lambda p: limit * eta_v * eta_hm / (p - p_t) - g * (p - p_load), 2.1e5, 1.4e6, xtol=1e-6)
    assert abs(out["p_s"] - p_closed) < 1e-3, (out["p_s"], p_closed)  # Pa; measured: equal
    assert out["P_shaft"] == pytest.approx(limit, rel=1e-12) and out["power_limited"] == 1.0
    assert out["P_pump"] == pytest.approx(limit * eta_v * eta_hm, rel=1e-12)
    assert 0.0 < out["eps"] < 1.0
    balance = out["V_pump"] - out["V_relief"] - out["V_consumers"] - out["V_stored"]
    assert abs(balance) < 1e-12 * out["V_pump"], balance
    # unlimited: the pump delivers what its own controls allow, more power than the limit, none reported
    assert unlimited["power_limited"] == 0.0 and unlimited["P_shaft"] > 1.5 * limit
    assert unlimited["P_shaft"] == pytest.approx(unlimited["P_pump"] / (eta_v * eta_hm), rel=1e-12)


@pytest.mark.parametrize("start", [(9e5, 3e5), (3e5, 9e5)], ids=["p1 higher", "p2 higher"])
def test_an_underlapped_spool_senses_the_higher_of_the_chambers_it_feeds(fmu_dir, start):
    """An underlapped spool at its centre opens both supply edges: its load-sensing pressure is the higher of the
    two chamber pressures, whichever chamber holds it (the highest load the pump must exceed)."""
    path = build_fmu("HydraulicCylinder", None, fmu_dir)
    par = {"overlap": -2e-7, "p1_0": start[0], "p2_0": start[1], "Q_rated": 2.5e-4, "u_rated": 1e-5, "dp_rated": 1e6}
    with Single(path, par) as cyl:
        cyl.set({"u": 0.0, "q": 1.396, "qd": 0.0})
        for _ in range(5):
            cyl.step(1e-3)
            p1, p2, p_ls = cyl.get("p1", "p2", "p_LS")
            assert abs(p1 - p2) > 1e4 and p_ls == max(p1, p2), (p1, p2, p_ls)


def test_two_consumers_at_saturation_share_the_flow_as_the_orifices_say(supply_fmu):
    """A fixed pump feeding two valves whose openings would pass more than it delivers: the supply pressure falls
    to where the two supply edges' orifice flows c x sqrt(p_s - p_k) add up to the pump's flow (closed form
    below the relief); the valve on the higher load gets less."""
    # the excavator's valves (150 l/min at 1 MPa per edge), the turbulent law unregularized (p_transition 0)
    par = {"rho": 850.0, "mu": 0.7, "Q_rated": 2.5e-3, "u_rated": 1e-4, "dp_rated": 1e6, "overlap": 0.0,
           "p_transition": 0.0, "p_tank": 1e5, "check_valve": 1, "Re_crit": 0.0,
           "flow_sharing": 0}
    loads, openings = (4e5, 8e5), (1e-5, 1.5e-5)
    c = valve.edge_coefficient(par["mu"], par["rho"], par["Q_rated"], par["u_rated"], par["dp_rated"])
    flows = {}

    def consumers(p):
        vals = dict(par, p_supply=p)
        for k, (pk, x) in enumerate(zip(loads, openings), start=1):
            flows[k] = chambers.edge_flow_parts(x, pk, par["p_tank"], vals)[0]  # the supply edge P -> 1
        # each valve's dQ/dp_s, the interface conductance a cylinder gives (c x / (2 sqrt(p_s - p_k)))
        g = [c * x / (2.0 * math.sqrt(max(p - pk, 1.0))) for pk, x in zip(loads, openings)]
        return {"Q[1]": flows[1], "Q[2]": flows[2], "G[1]": g[0], "G[2]": g[1]}
    out = run_supply(supply_fmu, {"p0": 1e6}, consumers, 1.0)
    q_pump = DEFAULTS["D_pump"] * DEFAULTS["n_pump"] * DEFAULTS["eta_v"]
    p_closed = brentq(lambda p: sum(c * x * math.sqrt(p - pk) for pk, x in zip(loads, openings)) - q_pump,
                      max(loads) + 1.0, DEFAULTS["p_relief"])
    assert out["Q_relief"] == 0.0 and out["p_s"] < DEFAULTS["p_relief"]  # saturated: all of it to the valves
    assert abs(out["p_s"] - p_closed) < 1e-8 * p_closed, (out["p_s"], p_closed)  # measured 1e-11 relative
    for k, (pk, x) in enumerate(zip(loads, openings), start=1):  # 1.65e-4 and 0.72e-4 m3/s
        assert flows[k] == pytest.approx(c * x * math.sqrt(p_closed - pk), rel=1e-8)  # measured 2e-11
    assert flows[1] > 2.0 * flows[2]  # the higher load gets less than half of the other's
    assert flows[1] + flows[2] == pytest.approx(q_pump, rel=1e-8)  # measured: equal


@pytest.fixture(scope="module")
def short_runs(tmp_path_factory, fmu_dir):
    """Both excavator scenarios through the CLI over 0-3 s: the pump saturates from 1.1 s on (docs/supply.md)."""
    runs = {}
    for path in (FIXED, LOAD_SENSING):
        out = tmp_path_factory.mktemp(path.stem)
        assert main(["run", str(path), "--stop", "3", "--out", str(out), "--no-progress", "--fmu-dir",
                     str(fmu_dir)]) == 0
        runs[path.stem] = load_scenario(path, stop_time=3.0), read_csv(out / "results.csv"), out
    return runs


@pytest.mark.parametrize("name", [FIXED.stem, LOAD_SENSING.stem])
def test_energy_balance_closes_within_one_percent(short_runs, name):
    """pump = relief + stored in the line + work on the mechanism + each valve's throttling, leakage and port
    reliefs, friction, end stops and the chambers' stored energy (energy.supply_balance)."""
    sc, res, out = short_runs[name]
    assert (out / "supply.png").stat().st_size > 10000
    # the plot's demand: the commanded motion asks twice the pump's 220 L/min (measured 441 L/min at 1.76 s), and
    # nothing before the arm starts at 1 s
    need = motion_demand(res, sc, ["boom", "stick", "bucket"])
    assert 1.5 * res["supply.Q_pump"].max() < need.max() < 3.0 * res["supply.Q_pump"].max()
    assert np.all(need[res.time < 0.99] < 1e-12)  # m3/s; measured 2e-15 (the rate differentiated from q_ref)
    saturated = (res["supply.eps"] >= 1.0) & (res["supply.Q_relief"] == 0.0) & (res["supply.Q_consumers"] > 0.0)
    assert saturated.sum() > 500  # the span covers a saturated phase (measured: 1768 and 1316 samples of 3000)
    b = supply_balance(res, sc)
    valves = sum(c["valve"] for c in b["consumers"].values())
    assert valves > 0.2 * b["pump"] and b["work on the mechanism"] != 0.0
    # measured: 0.053 % and 0.038 % of the pump's energy; leaving out a term such as friction (1.1 % and 10 %)
    # would fail it
    assert abs(b["residual"]) < 0.01 * b["pump"], b
    fluid = res["supply.V_pump"] - res["supply.V_relief"] - res["supply.V_consumers"] - res["supply.V_stored"]
    assert np.max(np.abs(fluid)) < 1e-12 * res["supply.V_pump"][-1]  # measured 5e-15 and 1e-14


BAD = [("D_pump", "0.0"), ("n_pump", "-25.0"), ("V_line", "0.0"), ("margin", "-1e5"), ("p_comp", "3.1e7")]


@pytest.mark.parametrize("key,value", BAD, ids=[b[0] for b in BAD])
def test_bad_supply_parameters_are_refused_by_the_cli(tmp_path, capsys, key, value):
    text = LOAD_SENSING.read_text()
    marker = "[instances.supply.parameters]\n"
    lines = text[text.index(marker):].split("\n")
    kept = [line for line in lines if not line.startswith(f"{key} ")]
    path = tmp_path / "bad.toml"
    path.write_text(text[:text.index(marker)] + "\n".join(kept).replace(marker, marker + f"{key} = {value}\n", 1))
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "bad.toml" in err and f"instances.supply.parameters.{key}" in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("key,value", BAD, ids=[b[0] for b in BAD])
def test_bad_supply_parameters_are_refused_by_the_fmu(supply_fmu, key, value):
    """fmi2ExitInitializationMode returns fmi2Error naming the parameter, in any host."""
    par = {key: float(value)}
    if key == "p_comp":
        par.update({"pump": 2, "p_relief": 3e7})
    with pytest.raises(FMICallException) as info:
        Single(supply_fmu, par).close()
    text = str(info.value)
    assert info.value.status == 3 and "fmi2ExitInitializationMode" in text and f"parameter {key} must be" in text, text


def joint_error(res, ref):
    """max abs(q - q_reference) over the joints at the reference's sample times that res has."""
    keep = np.isin(np.round(res.time * 1e6), np.round(ref.time * 1e6))
    pick = np.isin(np.round(ref.time * 1e6), np.round(res.time[keep] * 1e6))
    return max(float(np.max(np.abs(res[f"arm.q[{k}]"][keep] - ref[f"arm.q[{k}]"][pick]))) for k in (1, 2, 3))


def test_co_simulation_agrees_with_the_monolithic_reference_to_first_order(fmu_dir):
    """The fixed-pump excavator over 0-1.6 s (the pump saturates at 1.1 s): the co-simulation at 1 ms (zero-order
    hold) against the reference with the supply as a unit of its ODE, and the error halving with the step."""
    sc = load_scenario(FIXED, stop_time=1.6)
    res, ref = co_simulate(sc, fmu_dir=fmu_dir), solve_reference(sc)
    dq = joint_error(res, ref)
    dps = float(np.max(np.abs(res["supply.p_s"] - ref["supply.p_s"])))
    dp = max(float(np.max(np.abs(res[f"{c}.{x}"] - ref[f"{c}.{x}"]))) for c in ("boom", "stick", "bucket")
             for x in ("p1", "p2"))
    assert dq < 5e-4, dq  # rad; measured 2.6e-4 (the excavator on the ideal supply: 3.0e-4 over 0-2 s)
    assert dps < 1e4, dps  # Pa; measured 5.1e3 (of 1.8 to 31 MPa)
    assert dp < 7e4, dp  # Pa; measured 3.5e4
    assert np.ptp(ref["supply.p_s"]) > 2e7  # the span saw the supply fall from the relief pressure
    coarse = joint_error(co_simulate(load_scenario(FIXED, stop_time=1.6, step=2e-3), fmu_dir=fmu_dir), ref)
    assert 1.7 < coarse / dq < 2.4, (coarse, dq)  # first order: measured 2.02 (0.5 ms: 1.98; docs/supply.md)


def test_the_accumulator_covers_the_peak_demand_as_the_reference_says(fmu_dir):
    """The excavator on a pressure-compensated pump with a 40 l accumulator, 0-3 s: the valves draw up to twice
    the pump's flow and the accumulator gives the difference (its stored energy falls, the supply pressure with
    it, from the compensator's 28 MPa), the co-simulation at 1 ms against the reference with the accumulator in
    its ODE; the balance of energy and fluid closes."""
    sc = load_scenario(ACCUMULATOR, stop_time=3.0)
    res, ref = co_simulate(sc, fmu_dir=fmu_dir), solve_reference(sc)
    deficit = res["supply.Q_consumers"] - res["supply.Q_pump"]
    assert deficit.max() > 3e-3  # m3/s beyond the pump's 3.7e-3; measured 3.7e-3 (445 L/min drawn)
    released = res["supply.E_stored"][0] - res["supply.E_stored"].min()
    assert released > 5e4 and ref["supply.p_s"].min() < 2.6e7  # J, Pa; measured 7.5e4 J, 24.1 MPa
    assert float(np.max(res["supply.Q_relief"])) == 0.0  # the compensator, not the relief, holds 28 MPa
    dq = joint_error(res, ref)
    dps = float(np.max(np.abs(res["supply.p_s"] - ref["supply.p_s"])))
    dp = max(float(np.max(np.abs(res[f"{c}.{x}"] - ref[f"{c}.{x}"]))) for c in ("boom", "stick", "bucket")
             for x in ("p1", "p2"))
    assert dq < 8e-4, dq  # rad; measured 4.3e-4 (the fixed pump over 0-1.6 s: 2.6e-4)
    assert dps < 200.0, dps  # Pa; measured 59: the accumulator's compliance makes p_s slow
    assert dp < 9e4, dp  # Pa; measured 4.4e4
    b = supply_balance(res, sc)
    assert abs(b["residual"]) < 1e-3 * b["pump"], b  # measured 0.054 % of the pump's energy
    fluid = res["supply.V_pump"] - res["supply.V_relief"] - res["supply.V_consumers"] - res["supply.V_stored"]
    assert np.max(np.abs(fluid)) < 1e-12 * res["supply.V_pump"][-1]


def test_an_export_connects_the_consumers_conductances_to_the_supply(tmp_path):
    """Where a scenario leaves dQs_dps -> G[k] out, the export adds them with the joint interface models: the
    coupling that keeps libcosim stable at 2 ms (docs/supply.md: without them it fails at t = 1.834 s)."""
    from hydrocosim.export import plan_export
    text = FIXED.read_text()
    line = ', "interface models"]'
    assert text.count(line) == 3
    path = tmp_path / "no_g.toml"
    path.write_text(text.replace(line, "]"))
    plan = plan_export(load_scenario(path), "osp")
    pairs = {(c.src, c.dst) for c in plan.scenario.connections}
    for k, name in enumerate(("boom", "stick", "bucket"), start=1):
        assert ((name, "dQs_dps"), ("supply", f"G[{k}]")) in pairs
    assert "3 supply-consumer bond(s)" in plan.note
    bare = plan_export(load_scenario(path), "osp", interface_models=False)
    assert not any(c.dst[1].startswith("G[") for c in bare.scenario.connections)


def test_accumulator_volume_pressure_and_energy_agree_with_their_integrals():
    """The gas-charged accumulator (eqs. S5-S8): p(S) inverts S(p), the compliance is dS/dp, and the stored energy
    is the integral of (p - p_t) dS, each against an independent evaluation (quadrature, finite differences)."""
    from scipy.integrate import quad

    from hydrocosim.physics import supply as sup
    for kappa in (1.0, 1.4):
        par = {"V_line": 1e-3, "E": 1.3e9, "p0": 2e6, "p_tank": 1e5, "V_acc": 2e-3, "p_precharge": 5e6,
               "kappa_acc": kappa}
        for p in (3e6, 5e6, 7.5e6, 1.2e7):  # below the pre-charge (the line alone) and above it
            s = sup.stored_volume(p, par)
            assert sup.pressure_of_volume(s, par) == pytest.approx(p, rel=1e-12)
            if p != par["p_precharge"]:  # the compliance jumps there, as the gas starts to take fluid
                slope = (sup.stored_volume(p * (1 + 1e-6), par) - sup.stored_volume(p * (1 - 1e-6), par)) / (2e-6 * p)
                assert sup.compliance(p, par) == pytest.approx(slope, rel=1e-6)
            work = quad(lambda x, par=par: (x - par["p_tank"]) * sup.compliance(x, par), par["p0"], p,
                        points=[par["p_precharge"]] if p > par["p_precharge"] else None, epsabs=0.0, epsrel=1e-12)[0]
            assert sup.stored_energy(p, par) == pytest.approx(work, rel=1e-9)
        # p(S) for any S, not only those of a table of S(p): across the kink at the pre-charge (where Newton's
        # method alone cycles between the bracket's ends) to 1e-15 of p (measured 1.3e-15 at the worst)
        for s in np.linspace(-1e-6, 3e-4, 301):
            p = sup.pressure_of_volume(s, par)
            assert abs(sup.stored_volume(p, par) - s) < 1e-14 * sup.compliance(p, par) * p, s
        # above the pre-charge the gas takes far more than the line: at 7.5 MPa 5.0e-4 m3 (kappa 1.4) and 6.7e-4
        # (kappa 1) against the line's 4.2e-6
        assert sup.accumulator_volume(7.5e6, par) > 50 * par["V_line"] * (7.5e6 - par["p0"]) / par["E"]


@pytest.mark.parametrize("effects", [{}, {"G_int": 1e-12, "tau_valve": 0.02}], ids=["paper path", "general balance"])
def test_a_port_output_read_alone_is_the_one_read_with_every_output(fmu_dir, effects):
    """The supply and tank ports are an output group of their own, computed only when read: read first and
    alone after each step and input change, each is what a read of every output gives (the groups it is
    computed from brought up to date first), on the paper's path and on the general balance."""
    from hydrocosim.models import MODELS
    outputs = [v.name for v in MODELS["HydraulicCylinder"].declare() if v.causality == "output"]
    ports = ["Q_supply", "Q_tank", "p_LS", "dQs_dps", "P_loss_P1", "P_loss_2T"]
    path = build_fmu("HydraulicCylinder", None, fmu_dir)
    drawn = 0.0
    with Single(path, parameters=effects) as alone, Single(path, parameters=effects) as whole:
        for i in range(40):
            inputs = {"u": 1e-5 * math.sin(0.3 * i), "p_s": 1.5e6 - 2e4 * i, "q": 1.396 + 1e-3 * i}
            for fmu in (alone, whole):
                fmu.set(inputs)
                fmu.step(1e-3)
            name = ports[i % len(ports)]
            got = alone.get(name)
            assert got == whole.get(*outputs)[outputs.index(name)], (i, name)
            assert alone.get(*outputs) == whole.get(*outputs)
            drawn = max(drawn, abs(whole.get("Q_supply")))
    assert drawn > 1e-7  # the valve passed flow through the supply port
