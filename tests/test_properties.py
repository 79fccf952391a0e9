"""Property tests (hypothesis) on the physics core and the cylinder FMU: random geometries and parameters
keep Q = N s' equal to the virtual work of the rod force, M(q) symmetric positive definite and equal to
the kinetic energy's Hessian, the locked chamber's energy balance; random FMU inputs give finite outputs
or a refused step, never a NaN."""
import math

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from fmu_helpers import Single  # noqa: E402
from hydrocosim.build import build_fmu, c_compiler  # noqa: E402
from hydrocosim.physics import dynamics as dyn  # noqa: E402
from hydrocosim.physics import hydraulics as hyd  # noqa: E402
from hydrocosim.physics import kinematics as kin  # noqa: E402

coord = st.floats(-1.0, 1.0, allow_nan=False)
vec = st.tuples(coord, coord, coord)
angle = st.floats(-3.0, 3.0, allow_nan=False)
FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FAST
@given(a=vec, L=vec, b=vec, rpy=st.tuples(angle, angle, angle), q=angle, n=st.floats(-1e5, 1e5))
def test_generalized_force_is_the_virtual_work_of_the_rod_force(a, L, b, rpy, q, n):
    """Q = N s'(q) equals N d|r|/dq by a central difference (virtual work of a force along the rod)."""
    c = kin.rpy_matrix(rpy)
    try:
        s, sp = kin.cylinder_kinematics(q, a, L, b, 0.0, c)
        h = 1e-6
        sm, _ = kin.cylinder_kinematics(q - h, a, L, b, 0.0, c)
        spl, _ = kin.cylinder_kinematics(q + h, a, L, b, 0.0, c)
    except ValueError:
        return  # coinciding hinges: no force direction
    if s < 1e-3:  # the rod length is a kink at zero length
        return
    fd = (spl - sm) / (2 * h)
    assert kin.generalized_force(n, sp) == pytest.approx(n * fd, rel=1e-5, abs=1e-6 * (1 + abs(n)))


@st.composite
def chains(draw):
    n = draw(st.integers(1, 5))
    offsets = [draw(vec) for _ in range(n)]
    masses = [draw(st.floats(0.1, 10.0)) for _ in range(n)]
    coms = [draw(vec) for _ in range(n)]
    inertias = []
    for _ in range(n):
        d = [draw(st.floats(0.01, 1.0)) for _ in range(3)]
        r = kin.rpy_matrix((draw(angle), draw(angle), draw(angle)))
        inertias.append(tuple(tuple(sum(r[i][k] * d[k] * r[j][k] for k in range(3)) for j in range(3))
                              for i in range(3)))
    axes = [kin.rpy_matrix((draw(angle), draw(angle), draw(angle))) for _ in range(n)]
    return dyn.Chain(offsets, masses, coms, inertias, axes)


@FAST
@given(chain=chains(), data=st.data())
def test_mass_matrix_is_symmetric_positive_definite_and_the_kinetic_energy_hessian(chain, data):
    n = chain.n
    q = [data.draw(angle) for _ in range(n)]
    qd = [data.draw(st.floats(-2.0, 2.0)) for _ in range(n)]
    m = np.array(dyn.mass_matrix(chain, q))
    assert np.allclose(m, m.T, rtol=0, atol=1e-12 * (1 + np.abs(m).max()))
    assert np.linalg.eigvalsh(m).min() > 0
    t = dyn.kinetic_energy(chain, q, qd)
    assert t == pytest.approx(0.5 * np.dot(qd, m @ np.array(qd)), rel=1e-9, abs=1e-12)


@FAST
@given(p=st.floats(-1e6, 3e7), vol=st.floats(1e-6, 1e-2), e=st.floats(1e8, 2e9), dv=st.floats(1e-3, 1.0),
       sign=st.sampled_from([-1.0, 1.0]))
def test_locked_chamber_energy_balance(p, vol, e, dv, sign):
    """With no valve flow dp = -E dV / V, and d[-(p + E) V] = -p dV: the work the fluid does on the piston."""
    h = 1e-7 * vol * dv * sign
    dp = -e * h / vol
    before, after = hyd.locked_chamber_energy(p, vol, e), hyd.locked_chamber_energy(p + dp, vol + h, e)
    # to first order in h; the remainder is -dp h = E h^2 / V, plus rounding of terms of size (|p| + E) |h|
    assert abs(after - before + p * h) <= 1.01 * e * h * h / vol + 1e-12 * (abs(p) + e) * vol


@pytest.fixture(scope="module")
def cylinder(fmu_dir):
    return build_fmu("HydraulicCylinder", None, fmu_dir)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(q=st.floats(-10.0, 10.0), qd=st.floats(-50.0, 50.0), u=st.floats(-1e-4, 1e-4),
       h=st.sampled_from([1e-5, 1e-3, 0.05]), features=st.booleans())
def test_random_inputs_give_finite_outputs_or_a_refused_step(cylinder, q, qd, u, h, features):
    par = {"G_int": 1e-13, "end_stops": 1, "s_min": -5.0, "s_max": 5.0, "tolerance": 1e-6} if features else {}
    names = ["Q", "N", "p1", "p2", "dQ_dq", "dQ_dqd", "dQ_dt", "s", "sd", "vol1", "vol2"]
    with Single(cylinder, parameters=par, inputs={"q": 1.396, "qd": 0.0, "u": 0.0}) as cyl:
        cyl.set({"q": q, "qd": qd, "u": u})
        try:
            cyl.step(h)
            refused = False
        except Exception as error:  # a refused step: fmpy raises on fmi2Discard / fmi2Error
            assert "status" in str(error).lower() or "discard" in str(error).lower()
            refused = True
        status, values = cyl.get_in_error(*names)  # in error: the last good values, with fmi2Error
        assert status == (3 if refused and c_compiler() else 0), status
        assert all(math.isfinite(v) for v in values), dict(zip(names, values))
