"""``bodyshape``: the application and its headless subcommands."""

from __future__ import annotations

import argparse
import json
import logging
import sys

import numpy as np

from . import __version__
from .errors import BodyShapeError, run_command

log = logging.getLogger(__name__)


def cmd_measure(args) -> int:
    from .measure import Measurer
    from .meshes import read_body
    from .vocabulary import BY_NAME

    measurer = Measurer()
    vertices = read_body(args.mesh, measurer.template)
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


def _fmt_value(unit: str, value: float, units: str = "cm") -> str:
    if unit == "kg":
        return f"{value:7.2f} kg"
    if unit == "m":
        return f"{value * 100:7.1f} cm" if units != "in" else f"{value / 0.0254:7.2f} in"
    if unit == "year":
        return f"{value:7.1f} y"
    return f"{value:7.2f}"  # dimensionless (sex: 0 female, 1 male)


def _print_table(model, requested: dict, achieved: dict, hold=()) -> None:
    width = max(map(len, model.attribute_names))
    print(f"{'attribute':<{width}}  {'requested':>10}  {'achieved':>10}")
    for a in model.attributes:
        req = (_fmt_value(a.unit, requested[a.name]) if a.name in requested
               else "held" if a.name in hold else "-")
        print(f"{a.name:<{width}}  {req:>10}  {_fmt_value(a.unit, achieved[a.name]):>10}")


def _note_blend(model, values: dict) -> None:
    if "sex" in model.attribute_names and "sex" not in values:
        print("bodyshape: note: the combined model without --set sex=0 (female) or 1 (male) "
              "blends both sexes as the population trend implies", file=sys.stderr)


def _warn_outside(model, values: dict) -> None:
    for name, x in values.items():
        a = model.attribute(name)
        if not a.percentile(1) <= x <= a.percentile(99):
            print(f"bodyshape: warning: {name} = {x:g} {a.unit} is outside the population's "
                  f"1st-99th percentiles ({a.percentile(1):g}-{a.percentile(99):g}); the body "
                  "is an extrapolation", file=sys.stderr)


def cmd_gui(args) -> int:
    from .qt.app import run

    return run(args.model, args.individual)


def cmd_info(args) -> int:
    from .model import ShapeModel

    m = ShapeModel.load(args.model)
    meta = m.metadata
    ev = meta.get("explained_variance_ratio", [])
    print(f"model      {m.name} ({meta['sex']}), {m.path}")
    print(f"subjects   {meta['n_subjects']}")
    print(f"shape      {m.n_vertices} vertices, {len(m.faces)} triangles, "
          f"{m.n_components} components ({100 * sum(ev[:m.n_components]):.2f} % of the variance)")
    prov = meta["provenance"]
    print(f"built      {prov.get('date')} by {prov.get('builder')} from {prov.get('corpus')}"
          f" (sha256 {str(prov.get('corpus_sha256'))[:12]}...)")
    print("attributes (population 5th-95th percentile):")
    width = max(map(len, m.attribute_names))
    for a in m.attributes:
        print(f"  {a.name:<{width}}  {_fmt_value(a.unit, a.percentile(5))} - "
              f"{_fmt_value(a.unit, a.percentile(95))}   {a.definition}")
    return 0


def _write_body(args, model, vertices) -> None:
    from .meshes import write_mesh

    write_mesh(args.output, vertices, model.faces, fmt=args.format, resolution=args.resolution)
    print(f"wrote {args.output}", file=sys.stderr)


def cmd_synth(args) -> int:
    from .model import ShapeModel
    from .synth import parse_assignments, read_requests, synthesize, synthesize_batch, to_si

    model = ShapeModel.load(args.model)
    if args.batch:
        if args.set:
            raise BodyShapeError("--batch and --set do not mix: put the values in the CSV")
        requests = read_requests(args.batch, model, units=args.units)
        for _, values in requests:
            _warn_outside(model, values)
        result = synthesize_batch(model, requests, args.output, fmt=args.format or "ply",
                                  resolution=args.resolution, others=args.others,
                                  force=args.force, exact=args.exact)
        for rid, message in result.warnings:
            print(f"bodyshape: warning: {rid}: {message}", file=sys.stderr)
        print(f"wrote {result.n_bodies} bodies and achieved.csv to {args.output}",
              file=sys.stderr)
        return 0
    values = model.check_values(to_si(model, parse_assignments(args.set), args.units))
    _warn_outside(model, values)
    _note_blend(model, values)
    body = synthesize(model, values, others=args.others, exact=args.exact)
    _print_table(model, values, body.achieved)
    if body.message:
        print(f"bodyshape: warning: {body.message}", file=sys.stderr)
    _write_body(args, model, body.vertices)
    return 0


def cmd_edit(args) -> int:
    from .meshes import read_body
    from .model import ShapeModel
    from .synth import edit_body, parse_assignments, to_si

    model = ShapeModel.load(args.model)
    vertices = read_body(args.individual, model.template)
    changes = model.check_values(to_si(model, parse_assignments(args.set), args.units))
    if not changes:
        raise BodyShapeError("nothing to change: give --set NAME=VALUE")
    hold = [h.strip() for h in (args.hold or "").split(",") if h.strip()]
    for h in hold:
        model.attribute(h)
    body = edit_body(model, vertices, changes, hold=hold, exact=args.exact)
    _print_table(model, changes, body.achieved, hold=hold)
    if body.message:
        print(f"bodyshape: warning: {body.message}", file=sys.stderr)
    _write_body(args, model, body.vertices)
    return 0


def cmd_render(args) -> int:
    from pathlib import Path

    from .meshes import read_body
    from .model import ShapeModel
    from .render import parse_size, render_png
    from .synth import parse_assignments, synthesize, to_si

    if Path(args.output).suffix.lower() != ".png":
        raise BodyShapeError(f"{args.output}: the render is a PNG; name it .png")
    width, height = parse_size(args.size)
    model = ShapeModel.load(args.model)
    if args.mesh:
        vertices = read_body(args.mesh, model.template)
    else:
        values = model.check_values(to_si(model, parse_assignments(args.set), args.units))
        _warn_outside(model, values)
        _note_blend(model, values)
        body = synthesize(model, values, exact=args.exact)
        vertices = body.vertices
    render_png(vertices, model.faces, args.output, view=args.view, size=(width, height),
               ruler=not args.no_ruler)
    print(f"wrote {args.output}", file=sys.stderr)
    return 0


def _hold_values(model, hold_text: str | None, values: dict) -> dict:
    """``--hold a,b``: held at the value given with --set, else at the model's mean."""
    hold = {}
    for h in [t.strip() for t in (hold_text or "").split(",") if t.strip()]:
        hold[h] = values.get(h, model.attribute(h).mean)
    return hold


def cmd_trend(args) -> int:
    from pathlib import Path

    from .explore import trend_bodies
    from .model import ShapeModel
    from .render import MAX_TREND_BODIES, render_strip
    from .synth import parse_assignments, to_si

    if Path(args.output).suffix.lower() != ".png":
        raise BodyShapeError(f"{args.output}: the strip is a PNG; name it .png")
    if not 2 <= args.n <= MAX_TREND_BODIES:
        raise BodyShapeError(f"-n must be from 2 to {MAX_TREND_BODIES}, got {args.n}")
    model = ShapeModel.load(args.model)
    model.attribute(args.attribute)
    values = model.check_values(to_si(model, parse_assignments(args.set), args.units))
    hold = _hold_values(model, args.hold, values)
    bodies = trend_bodies(model, args.attribute, n=args.n, hold=hold, exact=args.exact)
    unit = model.attribute(args.attribute).unit
    labels = [f"{args.attribute}\n{_fmt_value(unit, v).strip()}" for v, _ in bodies]
    render_strip([(lab, v) for lab, (_, v) in zip(labels, bodies)], model.faces, args.output,
                 view=args.view)
    held = ", ".join(f"{k} {_fmt_value(model.attribute(k).unit, v).strip()}" for k, v in hold.items())
    print(f"wrote {args.output}: {args.attribute} from its 5th to 95th percentile; "
          f"{'held: ' + held if held else 'the others follow the population trend'}",
          file=sys.stderr)
    return 0


def cmd_predict(args) -> int:
    from .explore import conditional
    from .model import ShapeModel
    from .synth import parse_assignments, to_si

    model = ShapeModel.load(args.model)
    given = model.check_values(to_si(model, parse_assignments(args.set), args.units))
    if not given:
        raise BodyShapeError("give what you know with --set NAME=VALUE")
    mean, sd = conditional(model, given)
    pop = None
    if args.population:
        from model_builder.population import load_population  # noqa: PLC0415

        sex = model.metadata["sex"]
        if sex not in ("male", "female"):
            raise BodyShapeError("--population needs a per-sex model (male or female)")
        population = load_population()
        usable = {k: v for k, v in given.items() if k in population.variables}
        pm, pc = population.conditional(sex, usable)
        pop = {n: (pm[i], float(np.sqrt(max(pc[i, i], 0.0))))
               for i, n in enumerate(population.variables)}
    if args.json:
        out = {n: {"mean": mean[n], "sd": sd[n]} for n in model.attribute_names}
        if pop:
            for n, (m, s) in pop.items():
                if n in out:
                    out[n].update(population_mean=m, population_sd=s)
        print(json.dumps(out, indent=1))
        return 0
    width = max(map(len, model.attribute_names))
    head = f"{'attribute':<{width}}  {'expected':>10}  {'sd':>9}"
    if pop:
        head += f"  {'ANSUR II':>10}  {'sd':>9}"
    print(head)
    for a in model.attributes:
        line = f"{a.name:<{width}}  {_fmt_value(a.unit, mean[a.name]):>10}  " + (
            "     given" if a.name in given else f"{_fmt_value(a.unit, sd[a.name]):>9}")
        if pop and a.name in pop:
            m, s = pop[a.name]
            line += f"  {_fmt_value(a.unit, m):>10}  " + (
                "     given" if a.name in given else f"{_fmt_value(a.unit, s):>9}")
        print(line)
    return 0


def _add_output_options(s, batch: bool = False) -> None:
    s.add_argument("-o", "--output", required=True,
                   help="output folder" if batch else "mesh file to write (.ply, .obj, .stl, .glb)")
    s.add_argument("--format", choices=("ply", "obj", "stl", "glb"),
                   help="mesh format (default: from the file name; ply for --batch)")
    s.add_argument("--resolution", choices=("base", "fine"), default="base",
                   help="template resolution (13k vertices) or one Loop subdivision (53k)")


def _add_model_options(s) -> None:
    s.add_argument("--model", default=None,
                   help="model file, or a bundled model: male, female, all (default: all)")
    s.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="attribute value (metres, kilograms; see --units); repeatable")
    s.add_argument("--units", choices=("m", "cm", "mm", "in"), default="m",
                   help="unit of the lengths given with --set or in the CSV (default m)")
    s.add_argument("--exact", action="store_true",
                   help="refine the regression's body until its measured values are the "
                        "requested (and held) ones, to 1 mm and 0.1 kg")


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

    s = sub.add_parser("gui", help="open the slider window (the default without a command)")
    s.add_argument("--model", default=None,
                   help="model file or bundled name (male, female, all; default all)")
    s.add_argument("individual", nargs="?", help="start from this mesh (template topology)")
    s.set_defaults(func=cmd_gui)

    s = sub.add_parser("info", help="describe a model file")
    s.add_argument("model", nargs="?", default=None,
                   help="model file or bundled name (male, female, all; default all)")
    s.set_defaults(func=cmd_info)

    s = sub.add_parser("synth", help="synthesize a body (or one per CSV row) from measurements")
    _add_model_options(s)
    s.add_argument("--others", choices=("trend", "mean"), default="trend",
                   help="attributes not given follow the population trend (default) or sit "
                        "at the mean")
    s.add_argument("--batch", metavar="REQUESTS.csv",
                   help="one body per row: optional id column, a column per attribute")
    s.add_argument("--force", action="store_true", help="with --batch: replace a non-empty -o")
    _add_output_options(s)
    s.set_defaults(func=cmd_synth)

    s = sub.add_parser("edit", help="change an individual's measurements")
    s.add_argument("individual", help="mesh in template topology (a fitted scan, an export)")
    _add_model_options(s)
    s.add_argument("--hold", metavar="A,B,...",
                   help="attributes to keep at their current values (others follow the trend)")
    _add_output_options(s)
    s.set_defaults(func=cmd_edit)

    s = sub.add_parser("render", help="draw a body off screen into a PNG")
    _add_model_options(s)
    s.add_argument("--mesh", help="render this mesh (template topology) instead of --set values")
    s.add_argument("--view", choices=("front", "side", "back", "three-quarter"),
                   default="front")
    s.add_argument("--size", default="600x900", help="image size WIDTHxHEIGHT (default 600x900)")
    s.add_argument("--no-ruler", action="store_true", help="leave out the height ruler")
    s.add_argument("-o", "--output", required=True, help="PNG to write")
    s.set_defaults(func=cmd_render)

    s = sub.add_parser("trend", help="a strip of bodies along one attribute (Fig. 3 of the paper)")
    s.add_argument("attribute", help="the attribute varied from its 5th to 95th percentile")
    _add_model_options(s)
    s.add_argument("--hold", metavar="A,B,...",
                   help="attributes held (at their --set value, else the mean); the others "
                        "follow the population trend")
    s.add_argument("-n", type=int, default=5, help="bodies in the strip (default 5)")
    s.add_argument("--view", choices=("front", "side", "back", "three-quarter"),
                   default="front")
    s.add_argument("-o", "--output", required=True, help="PNG to write")
    s.set_defaults(func=cmd_trend)

    s = sub.add_parser("predict", help="the typical values of every attribute given some")
    _add_model_options(s)
    s.add_argument("--population", action="store_true",
                   help="also print the survey's own conditional statistics (per-sex models)")
    s.add_argument("--json", action="store_true", help="one JSON object")
    s.set_defaults(func=cmd_predict)
    return p


def main(argv: list[str] | None = None) -> int:
    import os

    # Without a display, VTK renders through EGL; saying so up front skips a
    # harmless "bad X server connection" warning.
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s: %(message)s")
    if args.command is None:
        from .qt.app import run

        return run()
    return run_command("bodyshape", args.func, args)


if __name__ == "__main__":
    sys.exit(main())
