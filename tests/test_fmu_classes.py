"""The FMU classes of fmu_src/ step in-process, without a build (hydrocosim.slaves), to the same bits as the built
FMUs in a host: the cylinder with its joint model and rod friction, the mechanism with its actuator models.
The in-process run is a fresh interpreter of its own, so that no FMU loaded there can lend it its bundled code."""
import json
import subprocess
import sys

import pytest

from fmu_helpers import Single

CASES = {
    "HydraulicCylinder": (None, {"F_static": 30.0, "F_coulomb": 20.0, "b_visc": 300.0, "G_int": 1e-12},
                          {"u": 2e-7, "qd": 0.05, "Minv": 0.8, "qdd_free": 0.3},
                          ("p1", "p2", "Q", "N_fric", "dQ_dq", "dQ_dqd", "dQ_dt")),
    "HydraulicMotor": (None, {"G_int": 4e-12}, {"u": 1e-5, "qd": 0.2, "Minv": 2e-5, "qdd_free": -0.1},
                       ("p1", "p2", "Q", "T_fric", "dQ_dq", "dQ_dqd", "dQ_dt", "Q_supply", "dQs_dps")),
    "Mechanism": (3, {"g[2]": -9.81}, {"Q[1]": 20.0, "Q[2]": -5.0, "Q[3]": 1.0, "K[1]": -2e4, "D[1]": -50.0},
                  ("q[1]", "q[2]", "q[3]", "qd[1]", "qdd[3]", "Minv[2]", "E_kin")),
}
IN_PROCESS = """
import json, sys
from hydrocosim.slaves import Harness
model, size, parameters, inputs, outputs, steps = json.loads(sys.argv[1])
assert "hydrocosim_fmu_common" not in sys.modules
with Harness(model, size, parameters) as unit:
    unit.start()
    rows, t = [], 0.0
    for k in range(steps):
        unit.set(**inputs)
        assert unit.step(t, 1e-3)
        t += 1e-3  # the time as the host below sums it
        rows.append([float(x) for x in unit.get(*outputs)])
import hydrocosim_fmu_common
assert hydrocosim_fmu_common.__file__.endswith("fmu_src/hydrocosim_fmu_common.py")
print(json.dumps([[x.hex() for x in row] for row in rows]))
"""


@pytest.mark.parametrize("model", CASES)
def test_an_fmu_class_steps_in_process_as_its_built_fmu(model, fmu_dir):
    size, parameters, inputs, outputs = CASES[model]
    steps = 50
    done = subprocess.run([sys.executable, "-c", IN_PROCESS,
                           json.dumps([model, size, parameters, inputs, outputs, steps])],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    in_process = [[float.fromhex(x) for x in row] for row in json.loads(done.stdout)]
    identifier = f"{model}{size}" if size else model
    with Single(fmu_dir / f"{identifier}.fmu", parameters=parameters) as unit:
        built = []
        for _ in range(steps):
            unit.set(inputs)
            unit.step(1e-3)
            built.append(list(unit.get(*outputs)))
    assert in_process == built
    assert in_process[-1] != in_process[0]  # it moved
