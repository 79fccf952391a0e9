"""One FMU variable declared once: name, causality, unit, start, description, the range it must be in.

Standard library only: bundled into every FMU, which declares its variables and checks its parameters
from these declarations, as the scenario loader does.
"""
import math

POSITIVE, NONNEGATIVE, FINITE = "positive", "non-negative", "finite"
PAPER_Q0 = (1.396, -0.524, -1.222)  # the example's initial joint angles, rad


class Var:
    """One FMU variable. check is POSITIVE, NONNEGATIVE, FINITE or a (low, high, text) range."""

    def __init__(self, name, causality, unit="1", description="", start=0.0, type="Real",
                 check=FINITE, depends=(), optional=False, record_with=None):
        self.name, self.causality, self.unit = name, causality, unit
        self.optional = optional  # an input that may stay unconnected at its start value
        self.record_with = record_with  # an output in the default record only where this input is connected
        self.description, self.start, self.type = description, start, type
        self.check, self.depends = check, tuple(depends)

    def violation(self, value):
        """None if value is allowed, else a phrase saying what is allowed."""
        if self.type == "Integer":
            if isinstance(value, bool) or not isinstance(value, int):
                return "an integer"
        elif isinstance(value, bool) or not isinstance(value, (int, float)):
            return "a number"
        if not math.isfinite(value):
            return "a finite number"
        if self.check == POSITIVE and not value > 0:
            return "a positive number"
        if self.check == NONNEGATIVE and not value >= 0:
            return "a non-negative number"
        if isinstance(self.check, tuple):
            low, high, text = self.check
            if not (low(value) if callable(low) else value >= low) or not value <= high:
                return text
        return None


def vector(prefix, values, causality, unit, description, check=FINITE):
    """x[1], x[2], x[3] of a 3-vector."""
    return [Var(f"{prefix}[{i + 1}]", causality, unit, f"{description}, component {'xyz'[i]}", v, check=check)
            for i, v in enumerate(values)]


SWITCH = (0, 1, "0 (off) or 1 (on)")
SIGN_RANGE = (lambda v: v in (1.0, -1.0), 1.0, "1 or -1")
TABLE_SIZE = 32  # points of every time table (ValveProgram, JointTrajectory)
