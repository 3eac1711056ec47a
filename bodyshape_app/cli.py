"""``bodyshape``: the application and its headless subcommands."""

from __future__ import annotations

import argparse
import json
import logging
import sys

from . import __version__
from .errors import BodyShapeError

log = logging.getLogger(__name__)


def cmd_measure(args) -> int:
    from .measure import Measurer
    from .meshes import read_mesh
    from .vocabulary import BY_NAME

    vertices, _ = read_mesh(args.mesh)
    measurer = Measurer()
    measurer.template.check_vertices(vertices, what=str(args.mesh))
    values = measurer(vertices)
    if args.json:
        print(json.dumps({k: round(v, 6) for k, v in values.items()}, indent=1))
        return 0
    width = max(map(len, values))
    for name, value in values.items():
        info = BY_NAME[name]
        shown = f"{value:8.2f} kg" if info.unit == "kg" else f"{value * 100:8.1f} cm"
        print(f"{name:<{width}}  {shown}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="bodyshape",
        description="Synthesize and measure 3D human bodies from anthropometric measurements.")
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    s = sub.add_parser("measure", help="print the measurements of a mesh in template topology")
    s.add_argument("mesh", help="OBJ, PLY, STL or GLB mesh with the template's vertices")
    s.add_argument("--json", action="store_true",
                   help="one JSON object, name to value in SI units (m, kg)")
    s.set_defaults(func=cmd_measure)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s: %(message)s")
    if args.command is None:
        parser.print_help()
        print("\nThe desktop window arrives with the shape model; today the measurement"
              " commands are available.", file=sys.stderr)
        return 0
    try:
        return int(args.func(args) or 0)
    except BodyShapeError as exc:
        print(f"bodyshape: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
