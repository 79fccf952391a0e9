"""A no-op FMI 2.0 co-simulation unit for measuring the floor of bare FMU calls (benchmarks/bench_floor.py).

NoOp has N_IO real inputs u[1..N_IO] and N_IO real outputs y[1..N_IO] (enough to stand for any unit of
the seed or the 10-link chain: Mechanism10 has 40 inputs and 54 outputs), and a do_step that does nothing.
Its variables are read and written through getter/setter closures on a dict, the way the hydrocosim FMUs
declare theirs, so a call costs what the pythonfmu call path costs and nothing more.

Build with pythonfmu:  FmuBuilder.build_FMU("benchmarks/noop_fmu.py", dest=some_dir)  (hosts.build_noop)
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

N_IO = 64


class NoOp(Fmi2Slave):
    author = "hydrocosim benchmarks"
    description = f"No-op unit: {N_IO} real inputs, {N_IO} real outputs, do_step does nothing"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.v = {}
        for prefix, causality in (("u", Fmi2Causality.input), ("y", Fmi2Causality.output)):
            for i in range(1, N_IO + 1):
                name = f"{prefix}[{i}]"
                self.v[name] = 0.0
                setter = (lambda x, n=name: self.v.__setitem__(n, x)) if prefix == "u" else None
                self.register_variable(Real(name, causality=causality, variability=Fmi2Variability.continuous,
                                            getter=lambda n=name: self.v[n], setter=setter))

    def do_step(self, current_time, step_size):
        return True
