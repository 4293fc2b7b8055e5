"""The ``flexcosim`` command line: thin argparse handlers over the library."""
import argparse
import sys


def _build(args):
    from .build import build_all

    build_all(args.out, force=args.force, log=print)


def _list(args):
    from . import catalog
    from .build import build_all

    paths = build_all(args.fmus)
    if args.markdown:
        print(catalog.markdown(paths))
        return
    for model, path in paths.items():
        print(f"{model}  ({path})")
        for row in catalog.variables(path):
            print(f"  {row['name']:16s} {row['causality']:10s} {row['unit']:11s} {str(row['start']):>10s}  "
                  f"{row['description']}")


def make_parser():
    parser = argparse.ArgumentParser(prog="flexcosim", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("build", help="build the four FMUs (only those whose sources changed)")
    p.add_argument("--out", default="build/fmus", help="output folder (default: build/fmus)")
    p.add_argument("--force", action="store_true", help="rebuild even when up to date")
    p.set_defaults(handler=_build)
    p = sub.add_parser("list", help="every FMU with every variable (causality, unit, start, description)")
    p.add_argument("--fmus", default="build/fmus", help="FMU folder, built if needed (default: build/fmus)")
    p.add_argument("--markdown", action="store_true", help="print Markdown tables (as in the README)")
    p.set_defaults(handler=_list)
    return parser


def main(argv=None):
    args = make_parser().parse_args(argv)
    from .errors import FlexcosimError

    try:
        args.handler(args)
    except FlexcosimError as error:
        print(f"flexcosim {args.command}: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
