"""FMI 2.0 base-unit exponents of every unit the FMUs use (written into modelDescription.xml)."""

UNITS = {
    "1": {}, "m": {"m": 1}, "m2": {"m": 2}, "m3": {"m": 3}, "s": {"s": 1}, "kg": {"kg": 1},
    "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1}, "rad/s2": {"rad": 1, "s": -2},
    "m/s": {"m": 1, "s": -1}, "m/rad": {"m": 1, "rad": -1}, "m/s2": {"m": 1, "s": -2}, "m3/s": {"m": 3, "s": -1},
    "Pa": {"kg": 1, "m": -1, "s": -2}, "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2},
    "kg.m2": {"kg": 1, "m": 2}, "kg/m3": {"kg": 1, "m": -3},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1}, "N.m/s": {"kg": 1, "m": 2, "s": -3},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "rad/(N.m.s2)": {"kg": -1, "m": -2, "rad": 1},
    "N/m": {"kg": 1, "s": -2}, "N.s/m": {"kg": 1, "s": -1}, "m3/(s.Pa)": {"m": 4, "s": 1, "kg": -1},
    "m2/s": {"m": 2, "s": -1},
    "m2/rad": {"m": 2, "rad": -1}, "m2/(rad.s)": {"m": 2, "rad": -1, "s": -1}, "m2.s/rad": {"m": 2, "s": 1, "rad": -1},
    "rad.s": {"rad": 1, "s": 1},
    "1/s": {"s": -1}, "W": {"kg": 1, "m": 2, "s": -3}, "m3/Pa": {"m": 4, "s": 2, "kg": -1},
}
