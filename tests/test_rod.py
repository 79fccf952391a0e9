"""The rod's laws (physics/rod.py) pinned by closed forms: the Stribeck friction, its slope, the end stops with
their damper cut where it would pull, and the backward-Euler kick the cylinder's joint model takes them in.

The monolithic reference shares the physics core, so a slip in a law passes every comparison with it: only
closed forms catch one. Each check takes the module, so that the last test can run them on mutated copies."""
import math
import types
from pathlib import Path

import pytest

from hydrocosim.physics import rod

SOURCE = Path(rod.__file__).read_text()
FRICTION = dict(b_visc=300.0, f_coulomb=20.0, f_static=30.0, v_stribeck=0.01, v_slip=0.001)


def closed_friction(v, b_visc, f_coulomb, f_static, v_stribeck, v_slip):
    return (f_coulomb + (f_static - f_coulomb) * math.exp(-(v / v_stribeck) ** 2)) * math.tanh(v / v_slip) + b_visc * v


def check_friction_law(m):
    for v in (-0.05, -0.02, -0.01, -1e-3, -2e-4, 0.0, 3e-4, 5e-3, 0.01, 0.02, 0.04, 0.3):
        assert m.friction_force(v, *FRICTION.values()) == pytest.approx(closed_friction(v, **FRICTION), rel=1e-12,
                                                                         abs=1e-12)
    # the breakaway peak: at 0.01 m/s the Stribeck factor is exp(-1), at 0.02 exp(-4), far from rest tanh = 1
    assert m.friction_force(0.02, *FRICTION.values()) == pytest.approx(20 + 10 * math.exp(-4) + 300 * 0.02, rel=1e-9)
    assert m.friction_force(-0.02, *FRICTION.values()) == pytest.approx(-(20 + 10 * math.exp(-4) + 6.0), rel=1e-9)
    # F_static below F_coulomb counts as F_coulomb: plain Coulomb with its regularization
    assert m.friction_force(0.5, 0.0, 20.0, 0.0, 0.01, 0.001) == pytest.approx(20.0 * math.tanh(500.0), rel=1e-12)


def check_friction_slope(m):
    for v in (-0.03, -0.01, -1e-3, 0.0, 2e-4, 4e-3, 0.012, 0.05):
        h = 1e-7
        fd = (closed_friction(v + h, **FRICTION) - closed_friction(v - h, **FRICTION)) / (2 * h)
        assert m.friction_slope(v, *FRICTION.values()) == pytest.approx(fd, rel=1e-5, abs=1e-6)
    # at rest the slope is the regularized static friction's, F_S / v_slip, plus the viscous term
    assert m.friction_slope(0.0, *FRICTION.values()) == pytest.approx(30.0 / 0.001 + 300.0, rel=1e-12)


def check_end_stops(m):
    k, c, lo, hi = 1e7, 2e4, -0.1, 0.1
    assert m.end_stop_force(0.0, 1.0, lo, hi, k, c) == 0.0  # free stroke
    assert m.end_stop_force(0.101, 0.0, lo, hi, k, c) == pytest.approx(-1e4)  # past s_max: pushes back
    assert m.end_stop_force(0.101, 0.2, lo, hi, k, c) == pytest.approx(-1e4 - 4e3)  # damper adds while pressing in
    assert m.end_stop_force(0.101, -0.2, lo, hi, k, c) == pytest.approx(-1e4 + 4e3)  # and takes off leaving
    assert m.end_stop_force(0.101, -1.0, lo, hi, k, c) == 0.0  # leaving fast: the damper's share is cut, no pull
    assert m.end_stop_force(-0.102, 0.0, lo, hi, k, c) == pytest.approx(2e4)
    assert m.end_stop_force(-0.102, 2.0, lo, hi, k, c) == 0.0  # leaving the retracted stop fast: cut as well
    # the damper's share: the force less its spring part, with its slope -c only where it is not cut
    assert m.end_stop_damping(0.101, 0.2, lo, hi, k, c) == pytest.approx(-4e3)
    assert m.end_stop_damping(0.101, -1.0, lo, hi, k, c) == pytest.approx(1e4)
    assert m.end_stop_damping_slope(0.101, 0.2, lo, hi, k, c) == -c
    assert m.end_stop_damping_slope(0.101, -1.0, lo, hi, k, c) == 0.0
    assert m.end_stop_damping_slope(0.0, 0.2, lo, hi, k, c) == 0.0


def check_kick(m):
    # a linear damper f = -c v: backward Euler gives v = v0 / (1 + w c) for any w c
    for w, cc, v0 in ((1e-4, 3e3, 0.2), (0.5, 40.0, -1.3), (1e-3, 1e6, 2e-3)):
        assert m.dissipative_kick(v0, w, lambda v, cc=cc: (-cc * v, -cc)) == pytest.approx(v0 / (1 + w * cc),
                                                                                            rel=1e-13)
    # sharp Coulomb friction of level F: sliding on when |v0| > w F (v = v0 - w F sign v0), held at rest when not
    sharp = lambda v: (-20.0 * math.tanh(v / 1e-9), -20.0 / 1e-9 * (1 - math.tanh(v / 1e-9) ** 2))  # noqa: E731
    assert m.dissipative_kick(0.05, 1e-3, sharp) == pytest.approx(0.05 - 0.02, rel=1e-9)
    assert m.dissipative_kick(-0.05, 1e-3, sharp) == pytest.approx(-0.05 + 0.02, rel=1e-9)
    assert abs(m.dissipative_kick(0.01, 1e-3, sharp)) < 1e-8  # 0.01 < w F = 0.02: stuck
    # the Stribeck law on a joint (s' = 0.15): the root of v = v0 + w f(v) and between 0 and v0
    sp = 0.15
    law = lambda v: (-m.friction_force(sp * v, *FRICTION.values()) * sp,  # noqa: E731
                     -m.friction_slope(sp * v, *FRICTION.values()) * sp * sp)
    for v0 in (-0.4, -0.02, -1e-3, 1e-5, 4e-3, 0.3):
        v = m.dissipative_kick(v0, 2e-3, law)
        assert v == pytest.approx(v0 + 2e-3 * closed_friction(sp * v, **FRICTION) * -sp, rel=1e-12, abs=1e-15)
        assert min(0.0, v0) <= v <= max(0.0, v0)


CHECKS = [check_friction_law, check_friction_slope, check_end_stops, check_kick]


@pytest.mark.parametrize("check", CHECKS, ids=[c.__name__ for c in CHECKS])
def test_rod_law(check):
    check(rod)


# slips that each passed every test of the cylinder, the reference and the energy balance before these checks
SLIPS = {
    "Stribeck exp(-|v/v_S|)": ("math.exp(-(sd / v_stribeck) ** 2)) * math.tanh", "math.exp(-abs(sd / v_stribeck))) "
                                                                                 "* math.tanh"),
    "end stop's damper not cut": ("return min(0.0, -k * (s - s_max) - c * sd)", "return -k * (s - s_max) - c * sd"),
    "kick weight doubled": ("g = v - v_free - weight * f\n", "g = v - v_free - 2.0 * weight * f\n"),
    "friction slope without the viscous term": ("return dlevel * th + level * (1.0 - th * th) / v_slip + b_visc",
                                                "return dlevel * th + level * (1.0 - th * th) / v_slip"),
}


@pytest.mark.parametrize("slip", SLIPS, ids=list(SLIPS))
def test_each_slip_in_a_law_is_caught(slip):
    old, new = SLIPS[slip]
    assert old in SOURCE
    mutant = types.ModuleType("rod_mutant")
    exec(compile(SOURCE.replace(old, new), "rod_mutant", "exec"), mutant.__dict__)
    failed = []
    for check in CHECKS:
        try:
            check(mutant)
        except AssertionError:
            failed.append(check.__name__)
    assert failed, f"no check catches the slip {slip!r}"
