"""Errors that the CLI reports as one message with an exit code, never as a traceback."""


class InputError(Exception):
    """Bad user input (scenario file, key, option): exit code 2."""

    exit_code = 2


class SimulationError(Exception):
    """A run that could not be completed (an FMU refused a step): exit code 1."""

    exit_code = 1


class BuildError(Exception):
    """An FMU could not be built (a compiler that fails, a pythonfmu without its binaries): exit code 1."""

    exit_code = 1
