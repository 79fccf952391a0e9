"""Build the hydrocosim FMUs into build/fmus/: every model at its default size unless told otherwise.

    python build_fmu.py [--links 3 10] [--channels 3] [--out build/fmus] [--force] [--pure]

The same build as `hydrocosim build` (hydrocosim.build); this script only chooses the sizes.
"""
import argparse
import sys

from hydrocosim.build import DEFAULT_FMU_DIR, build_all
from hydrocosim.errors import InputError
from hydrocosim.models import MODELS


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    keys = sorted({spec.size_key for spec in MODELS.values() if spec.size_key})
    for key in keys:
        parser.add_argument(f"--{key}", type=int, nargs="+", help=f"sizes ({key}) of the models that take them")
    parser.add_argument("--out", default=str(DEFAULT_FMU_DIR), help="output folder")
    parser.add_argument("--force", action="store_true", help="rebuild even when up to date")
    parser.add_argument("--pure", action="store_true", default=None, help="the physics core not compiled")
    args = parser.parse_args(argv)
    wanted = [(name, size) for name, spec in MODELS.items()
              for size in ((getattr(args, spec.size_key) or [spec.default_size]) if spec.size_key else [None])]
    try:
        for path in build_all(wanted, args.out, args.force, args.pure).values():
            print(path)
    except InputError as error:
        print(f"build_fmu.py: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
