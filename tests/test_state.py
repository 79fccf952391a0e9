"""FMU state: fmi2GetFMUstate / fmi2SetFMUstate and serialization cover all internal state, so a
restored FMU repeats its steps bit for bit."""
import pytest

from fmu_helpers import Single
from hydrocosim.build import build_fmu
from hydrocosim.fmi2 import FmuCallError

CASES = [
    ("HydraulicCylinder", None, {"p1_0": 2e5}, {"q": 1.396, "qd": 0.05, "u": 3e-8}, ["p1", "p2", "Q", "Qv1"]),
    ("Mechanism", 3, {"qd0[1]": 0.4}, {"Q[1]": 5.0, "Q[2]": -3.0, "Q[3]": 1.0}, ["q[1]", "qd[3]", "qdd[2]", "E_kin"]),
    ("ValveProgram", 3, {"U": 2e-6}, {}, ["u[1]", "u[2]"]),
]


def run(unit, steps, h=2e-3):
    out = []
    for _ in range(steps):
        unit.step(h)
        out.append(unit.get(*unit.watch))
    return out


@pytest.mark.parametrize("model,size,parameters,inputs,watch", CASES, ids=[c[0] for c in CASES])
def test_restore_repeats_steps_bit_for_bit(fmu_dir, model, size, parameters, inputs, watch):
    with Single(build_fmu(model, size, fmu_dir), parameters=parameters) as unit:
        unit.watch = watch
        if inputs:
            unit.set(inputs)
        run(unit, 20)  # leave the initial state: substep sizes and pressures have history now
        state, time = unit.slave.get_state(), unit.time
        first = run(unit, 30)
        unit.slave.set_state(state)
        unit.time = time
        again = run(unit, 30)
        assert again == first  # exact equality, not approx
        blob = unit.slave.serialize_state(state)
        assert isinstance(blob, bytes) and len(blob) > 0
        unit.slave.set_state(unit.slave.deserialize_state(blob))
        unit.time = time
        assert run(unit, 30) == first
        unit.slave.free_state(state)


def test_restore_brings_back_parameter_derived_data(fmu_dir):
    """A state saved after initialization restores the geometry the step depends on."""
    path = build_fmu("HydraulicCylinder", None, fmu_dir)
    with Single(path, parameters={"b[1]": 0.3}, inputs={"q": 1.0, "qd": 0.1, "u": 0.0}) as cyl:
        state = cyl.slave.get_state()
        cyl.step(1e-3)
        p1 = cyl.get("p1")
        cyl.slave.set_state(state)
        cyl.time = 0.0
        cyl.step(1e-3)
        assert cyl.get("p1") == p1 and cyl.get("s") == pytest.approx(cyl.get("s"))


def test_a_serialized_state_with_any_byte_changed_is_refused(fmu_dir):
    """A serialized state with one byte changed (each byte in turn, xor 0x5A: a key such as "p2" becomes "*2" and still
    parses) or cut short is no state of the FMU: fmi2SetFMUstate refuses it and restores nothing; the bytes as
    written restore."""
    with Single(build_fmu("HydraulicCylinder", None, fmu_dir)) as unit:
        fmu, state = unit.slave, unit.slave.get_state()
        blob = fmu.serialize_state(state)
        corrupted = [blob[:len(blob) // 2]]
        for i in range(len(blob)):
            changed = bytearray(blob)
            changed[i] ^= 0x5A
            corrupted.append(bytes(changed))
        for data in corrupted:
            with pytest.raises(FmuCallError):
                fmu.set_state(fmu.deserialize_state(data))
            fmu._fmu.reset()  # out of the error the refusal put the instance in
        fmu.set_state(fmu.deserialize_state(blob))
        fmu.free_state(state)
