"""FMI 2.0 base-unit exponents of the units the FMUs declare (written into modelDescription.xml): any unit written
as products (".") of symbols with integer powers, over at most one "/" and a bracketed denominator ("m3/(s.Pa)"),
from the base symbols kg, m, s, rad and the derived N, Pa, J, W; the table lists the ones in use and checks the
parser."""
import re

DERIVED = {"N": {"kg": 1, "m": 1, "s": -2}, "Pa": {"kg": 1, "m": -1, "s": -2}, "J": {"kg": 1, "m": 2, "s": -2},
           "W": {"kg": 1, "m": 2, "s": -3}}
BASE = ("kg", "m", "s", "rad")


def base_units(text):
    """{base symbol: exponent} of a unit such as "rad/(N.m.s2)"; ValueError naming what it cannot read."""
    top, _, bottom = text.partition("/")
    out = {}
    for part, sign in ((top, 1), (bottom.strip("()"), -1)):
        for factor in filter(None, part.split(".")):
            found = re.fullmatch(r"([a-zA-Z]+)(-?\d*)", factor)
            if factor == "1":
                continue
            if not found or (found.group(1) not in BASE and found.group(1) not in DERIVED):
                raise ValueError(f"unit {text!r}: cannot read {factor!r} (symbols: {', '.join(BASE + tuple(DERIVED))})")
            power = sign * int(found.group(2) or 1)
            for base, e in DERIVED.get(found.group(1), {found.group(1): 1}).items():
                out[base] = out.get(base, 0) + power * e
    return {k: v for k, v in out.items() if v}


class _Units(dict):
    """The table, and any other unit read by base_units when it is first asked for."""

    def __missing__(self, unit):
        self[unit] = base_units(unit)
        return self[unit]


UNITS = _Units({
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
})
