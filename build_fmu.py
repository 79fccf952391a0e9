"""Build the hydrocosim FMUs into build/fmus/ (the seed scenario's set unless told otherwise).

    python build_fmu.py [--links 3] [--channels 3] [--out build/fmus] [--force]
"""
import argparse
import sys

from hydrocosim.build import DEFAULT_FMU_DIR, build_all
from hydrocosim.errors import InputError


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--links", type=int, nargs="+", default=[3], help="Mechanism sizes to build")
    parser.add_argument("--channels", type=int, nargs="+", default=[3], help="ValveProgram sizes to build")
    parser.add_argument("--out", default=str(DEFAULT_FMU_DIR), help="output folder")
    parser.add_argument("--force", action="store_true", help="rebuild even when up to date")
    args = parser.parse_args(argv)
    wanted = [("HydraulicCylinder", None)]
    wanted += [("Mechanism", n) for n in args.links] + [("ValveProgram", n) for n in args.channels]
    try:
        for path in build_all(wanted, args.out, args.force).values():
            print(path)
    except InputError as error:
        print(f"build_fmu.py: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
