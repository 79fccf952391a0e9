"""Drive one FMU by itself through the project's fmpy wrapper; the one-link arm of the scenario tests."""
from hydrocosim.fmi2 import FmuArchive, FmuInstance


class Single:
    """One slave with name-based get/set, initialized with the given parameters."""

    def __init__(self, path, parameters=None, inputs=None, name="unit"):
        self.archive = FmuArchive(path)
        try:
            self.slave = FmuInstance(self.archive, name)
        except BaseException:
            self.archive.close()
            raise
        try:
            self.slave.enter_initialization(0.0, None)
            values = dict(parameters or {}, **(inputs or {}))
            reals = {k: v for k, v in values.items() if isinstance(v, float)}
            ints = {k: v for k, v in values.items() if isinstance(v, int)}
            if reals:
                self.slave.set_real(self.slave.vr(list(reals)), list(reals.values()))
            if ints:
                self.slave.set_integer(self.slave.vr(list(ints)), list(ints.values()))
            self.slave.exit_initialization()
        except BaseException:  # a refused initialization: nothing is left behind
            self.close()
            raise
        self.time = 0.0

    def set(self, values):
        self.slave.set_real(self.slave.vr(list(values)), [float(v) for v in values.values()])

    def get(self, *names):
        out = self.slave.get_real(self.slave.vr(list(names)))
        return out[0] if len(names) == 1 else out

    def get_in_error(self, *names):
        """(status, values) of fmi2GetReal called directly: what an instance in error returns (fmpy raises)."""
        return raw_get_real(self.slave._fmu, self.slave.vr(list(names)))

    def step(self, h):
        self.slave.do_step(self.time, h)
        self.time += h

    def close(self):
        self.slave.free()
        self.archive.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def one_link_arm(q0, qd0=0.0):
    """The paper's link 1 (horizontal plane, gravity along -z) as a scenario's instance `arm`, in TOML."""
    return f"""[instances.arm]
model = "Mechanism"
links = 1
[instances.arm.parameters]
m = [6.0]
c = [[0.4, 0.0, 0.0]]
Ixx = [0.32]
Iyy = [0.32]
Izz = [0.32]
q0 = [{q0}]
qd0 = [{qd0}]
g = [0.0, 0.0, -9.81]
"""


def raw_get_real(fmu, vrs):
    """fmi2GetReal of an fmpy FMU2Slave called directly: (status, values) whatever the status."""
    import ctypes
    n = len(vrs)
    values = (ctypes.c_double * n)()
    status = fmu.dll.fmi2GetReal(fmu.component, (ctypes.c_uint * n)(*vrs), ctypes.c_size_t(n), values)
    return status, list(values)
