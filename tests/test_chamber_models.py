"""The cylinder's two chamber models (physics.chamber_models): which one a cylinder gets, and that the paper's
path and the general balance, with its one extra effect made negligible, give the same step, flows, port edges
and rates: two independent implementations of eqs. 4-5 checked against each other."""
import pytest

from hydrocosim.models.hydraulic_cylinder import chamber_model
from hydrocosim.models.hydraulic_cylinder import variables as cylinder_variables
from hydrocosim.physics.chamber_models import GeneralChambers, PaperChambers

DEFAULTS = {v.name: v.start for v in cylinder_variables()}
S, SD = 0.01, 0.03  # rod position (m) and velocity (m/s), held over the step


def pair():
    """The paper's chambers and the general balance with an external leak of 1e-22 m3/(s.Pa) (0.1 nL/s at 1 MPa)."""
    return chamber_model(DEFAULTS), chamber_model(dict(DEFAULTS, G_ext1=1e-22))


def test_the_paper_defaults_get_the_paper_chambers_and_any_effect_the_general_balance():
    paper, general = pair()
    assert isinstance(paper, PaperChambers) and paper.n_spool == 0
    assert isinstance(general, GeneralChambers) and general.n_spool == 0
    assert chamber_model(dict(DEFAULTS, valve_order=2)).n_spool == 2
    assert isinstance(chamber_model(dict(DEFAULTS, b_visc=100.0)), PaperChambers)  # a rod effect: not the chambers'


@pytest.mark.parametrize("u", [8e-7, -5e-7, 0.0])
def test_both_paths_step_the_same_pressures(u):
    paper, general = pair()
    p0 = (6e5, 9e5)
    atol = 1e-10 * DEFAULTS["p_supply"]
    a1, a2, _, _ = paper.step(*p0, 1e-3, S, SD, [], u, [None, None], atol)
    b1, b2, _, _ = general.step(*p0, 1e-3, S, SD, [], u, [None, None], atol)
    assert abs(a1 - p0[0]) > 1e3 and abs(a2 - p0[1]) > 1e3  # the step moves them
    # the general path's laminar floor (1e-6 p_supply at each edge) is all that differs
    assert b1 == pytest.approx(a1, rel=1e-7) and b2 == pytest.approx(a2, rel=1e-7)


@pytest.mark.parametrize("u", [8e-7, -5e-7])
def test_both_paths_give_the_same_flows_edges_and_rates(u):
    paper, general = pair()
    for model in (paper, general):
        model.supply(2.0e6)  # a HydraulicSupply's pressure in force on both
    p = (6e5, 9e5)
    (fa, na, ga), (fb, nb, gb) = paper.valve(*p, [], u), general.valve(*p, [], u)
    for key in ("Qv1", "Qv2", "u_spool"):
        assert fb[key] == pytest.approx(fa[key], rel=1e-9)
    assert nb == pytest.approx(na, rel=1e-9) and gb == pytest.approx(ga, rel=1e-6)
    edges_a, fed_a, slopes_a = paper.supply_edges(*p, fa, ga)
    edges_b, fed_b, slopes_b = general.supply_edges(*p, fb, gb)
    assert fed_a == fed_b and edges_b == pytest.approx(edges_a, rel=1e-9, abs=1e-18)
    assert slopes_b == pytest.approx(slopes_a, rel=1e-6)
    assert general.rates(list(p), S, SD, [], u)[0] == pytest.approx(paper.rates(list(p), S, SD, [], u)[0], rel=1e-9)
    assert paper.volumes(S) == general.volumes(S) and paper.moduli(*p) == general.moduli(*p)
