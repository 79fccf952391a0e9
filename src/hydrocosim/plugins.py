"""The registry of coupling algorithms: Python entry points of the group `hydrocosim.algorithms`, where the
built-in ones are registered too (pyproject.toml) and where a user's package registers its own, the way
pytest and Dask find their plug-ins. A scenario names an algorithm by its registered name; the command line
may also name `module:Class` for a quick experiment."""
import importlib
from importlib.metadata import entry_points

from .errors import InputError

GROUP = "hydrocosim.algorithms"


def algorithm_names():
    """The registered names, sorted."""
    return sorted({ep.name for ep in entry_points(group=GROUP)})


def algorithm_class(name):
    """The class registered as name, or named module:Class; InputError says what is allowed."""
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as error:
            raise InputError(f"cannot load the algorithm {name!r}: {error}") from None
    found = [ep for ep in entry_points(group=GROUP) if ep.name == name]
    if not found:
        names = algorithm_names()
        hint = ", ".join(names) if names else "none: is hydrocosim installed (pip install -e .)?"
        raise InputError(f"must be a registered algorithm ({hint}), got {name!r}")
    try:
        return found[0].load()
    except Exception as error:  # a broken plug-in: say which
        raise InputError(f"the algorithm {name!r} ({found[0].value}) cannot be loaded: {error}") from None
