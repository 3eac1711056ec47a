"""``bodyshape``: the application and its headless subcommands."""

from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import os
import sys
from pathlib import Path


from .. import __version__
from ..core.errors import BodyShapeError, missing_extra
from ..core.runner import run_command
from ..io.export import export_options
from ..population.explore import conditional, held_at, survey_conditional, trend_bodies
from .family import EXAMPLES as FAMILY_EXAMPLES, add_commands as add_family_commands
from .measure import cmd_measure, fine_note
from ..core.atomic import check_writable
from ..io.meshes import mesh_format, read_body, read_body_file, write_mesh
from ..model.shape_model import ShapeModel
from ..rig.poses import parse_pose, pose_body
from ..render.scene import MAX_TREND_BODIES, parse_size, render_png, render_strip
from ..model.batch import read_requests, synthesize_batch
from ..model.edit import edit_body
from ..model.synthesis import body_warning, synthesize, to_si
from .options import (add_exact, add_mesh_options, add_model, add_pose, add_units, add_view,
                      parse_assignments, parse_names)
from ..core.units import fmt, fmt_range, system_of
from ..core.vocabulary import FAITHFUL

log = logging.getLogger(__name__)


def _fmt_value(unit: str, value: float, units: str = "m") -> str:
    """A value for a table: in inches where lengths were typed in inches, else cm."""
    return fmt(value, unit, system_of(units))


def _print_table(model, requested: dict, achieved: dict, hold=(), units: str = "m",
                 mark_approximate: bool = True) -> None:
    width = max(map(len, model.attribute_names))
    print(f"{'attribute':<{width}}  {'requested':>10}  {'achieved':>10}")
    for a in model.attributes:
        req = (_fmt_value(a.unit, requested[a.name], units) if a.name in requested
               else "held" if a.name in hold else "-")
        # Demographics are not measurable on a mesh: the regression's guess.
        note = "" if a.measured else "  (predicted from the shape)"
        # A synthesized body's unset approximate values are the corpus's anatomy
        # (an edited mesh's are its own: edit marks none).
        if mark_approximate and a.approximate and a.name not in requested:
            note = f"  (~ approximate: {a.miss_phrase(system_of(units))})"
        print(f"{a.name:<{width}}  {req:>10}  {_fmt_value(a.unit, achieved[a.name], units):>10}"
              f"{note}")


def _note_blend(model, values: dict) -> None:
    if "sex" in model.attribute_names and "sex" not in values:
        print("bodyshape: note: the combined model without --set sex=0 (female) or 1 (male) "
              "blends both sexes as the population trend implies", file=sys.stderr)


def _warn_outside(model, values: dict, units: str = "m", who: str = "") -> None:
    """Warn of each value outside the population's 1st-99th percentiles
    (``who``: a batch row's id, in front of each warning)."""
    system = system_of(units)
    for name, x in values.items():
        a = model.attribute(name)
        if not a.percentile(1) <= x <= a.percentile(99):
            print(f"bodyshape: warning: {who}{name} = {fmt(x, a.unit, system)} is outside the "
                  f"population's 1st-99th percentiles "
                  f"({fmt_range(a.percentile(1), a.percentile(99), a.unit, system)}); the body "
                  "is an extrapolation", file=sys.stderr)


def cmd_gui(args) -> int:
    # Deferred on purpose: Qt loads only for the window, never for the
    # headless commands (and qt.app first checks the system libraries); an
    # install without the window's extra says which to add.
    # find_spec looks without importing: PySide6 imported without its system
    # libraries would abort the process (qt.app checks those first).
    for module in ("PySide6", "pyvista", "pyvistaqt", "matplotlib"):
        if importlib.util.find_spec(module) is None:
            raise missing_extra(ModuleNotFoundError(name=module), "window", "the window")
    from ..qt.app import run

    return run(args.model, args.individual)


def cmd_info(args) -> int:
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
    print("attributes (population 5th-95th percentile; ~: approximate, see below):")
    width = max(map(len, m.attribute_names))
    for a in m.attributes:
        mark = "~" if a.approximate else " "
        print(f"  {a.name:<{width}}  {fmt_range(a.percentile(5), a.percentile(95), a.unit):>15}"
              f" {mark} {a.definition}")
    rough = [a for a in m.attributes if a.approximate]
    if rough:
        f = FAITHFUL
        print(f"approximate: {len(rough)} measurement(s) the bodies this model was built from "
              f"missed their real twins' values by more than {f['length'] * 1e3:g} mm (lengths, "
              f"breadths), {f['girth'] * 1e3:g} mm (girths) or {f['mass']:g} kg at the median; "
              "where a body does not set one, it follows their anatomy, not the people's "
              "(each: the median miss, then the mean miss, body minus person):")
        for a in rough:
            print(f"  {a.name:<{width}}  median {a.miss_text('median', False):>9}  "
                  f"mean {a.miss_text():>10}")
    return 0


def _check_output(args) -> None:
    """Refuse an output the command cannot write before any work is done."""
    fmt = args.format if getattr(args, "batch", None) else mesh_format(args.output, args.format)
    if not getattr(args, "batch", None):
        check_writable(args.output)     # a folder, a device, /proc/x.ply: before the work
    # A pose file is read and checked now, not after the body is made.
    args.pose, note = export_options(args.rig, args.pose, fmt or "ply")
    if note:
        print(f"bodyshape: note: {note}", file=sys.stderr)


def _write_body(args, model, vertices) -> None:
    write_mesh(args.output, vertices, model.faces, fmt=args.format, resolution=args.resolution,
               rig=args.rig, pose=args.pose)
    print(f"wrote {args.output}", file=sys.stderr)


def cmd_synth(args) -> int:
    if args.batch and args.set:
        raise BodyShapeError("--batch and --set do not mix: put the values in the CSV")
    _check_output(args)
    model = ShapeModel.load(args.model)
    args.resolution = args.resolution or "base"
    if args.batch:
        requests = read_requests(args.batch, model, units=args.units)
        for rid, values in requests:
            _warn_outside(model, values, args.units, f"{rid}: ")
        result = synthesize_batch(model, requests, args.output, fmt=args.format or "ply",
                                  resolution=args.resolution, others=args.others,
                                  force=args.force, exact=args.exact, rig=args.rig,
                                  pose=args.pose)
        for rid, message in result.warnings:
            print(f"bodyshape: warning: {rid}: {message}", file=sys.stderr)
        noun = "body" if result.n_bodies == 1 else "bodies"
        print(f"wrote {result.n_bodies} {noun} and achieved.csv to {args.output}",
              file=sys.stderr)
        return 0
    values = model.check_values(to_si(model, parse_assignments(args.set), args.units))
    _warn_outside(model, values, args.units)
    _note_blend(model, values)
    body = synthesize(model, values, others=args.others, exact=args.exact,
                      resolution=args.resolution)
    # The file first: a closed stdout (| head) must not cost the user the file.
    _write_body(args, model, body.vertices)
    note = body_warning(model, body, args.exact)
    if note:
        print(f"bodyshape: warning: {note}", file=sys.stderr)
    _print_table(model, values, body.achieved, units=args.units)
    fine_note(args.resolution)
    return 0


def cmd_edit(args) -> int:
    _check_output(args)
    model = ShapeModel.load(args.model)
    found = read_body_file(args.individual, model.template)
    vertices = found.vertices
    # A fine individual is edited, measured and written as the fine mesh it is.
    args.resolution = args.resolution or found.resolution
    changes = model.check_values(to_si(model, parse_assignments(args.set), args.units))
    if not changes:
        raise BodyShapeError("nothing to change: give --set NAME=VALUE")
    hold = parse_names(args.hold)
    for h in hold:
        model.attribute(h)
    body = edit_body(model, vertices, changes, hold=hold, exact=args.exact,
                     resolution=args.resolution)
    _write_body(args, model, body.vertices)     # before stdout, which may be closed
    if body.message:
        print(f"bodyshape: warning: {body.message}", file=sys.stderr)
    _print_table(model, changes, body.achieved, hold=hold, units=args.units,
                 mark_approximate=False)
    fine_note(args.resolution)
    return 0


def cmd_render(args) -> int:
    if Path(args.output).suffix.lower() != ".png":
        raise BodyShapeError(f"{args.output}: the render is a PNG; name it .png")
    width, height = parse_size(args.size)
    check_writable(args.output)
    # A pose file is read and checked now, not after the body is made.
    pose = parse_pose(args.pose)
    model = ShapeModel.load(args.model)
    if args.mesh:
        vertices = read_body(args.mesh, model.template)
    else:
        values = model.check_values(to_si(model, parse_assignments(args.set), args.units))
        _warn_outside(model, values, args.units)
        _note_blend(model, values)
        body = synthesize(model, values, exact=args.exact)
        vertices = body.vertices
    if not pose.is_rest:
        vertices = pose_body(vertices, pose).vertices
    render_png(vertices, model.faces, args.output, view=args.view, size=(width, height),
               ruler=not args.no_ruler)
    print(f"wrote {args.output}", file=sys.stderr)
    return 0


def cmd_trend(args) -> int:
    if Path(args.output).suffix.lower() != ".png":
        raise BodyShapeError(f"{args.output}: the strip is a PNG; name it .png")
    check_writable(args.output)
    if not 2 <= args.n <= MAX_TREND_BODIES:
        raise BodyShapeError(f"-n must be from 2 to {MAX_TREND_BODIES}, got {args.n}")
    model = ShapeModel.load(args.model)
    model.attribute(args.attribute)
    values = model.check_values(to_si(model, parse_assignments(args.set), args.units))
    hold = held_at(model, parse_names(args.hold), values)
    bodies = trend_bodies(model, args.attribute, n=args.n, hold=hold, exact=args.exact)
    unit = model.attribute(args.attribute).unit
    labels = [f"{args.attribute}\n{_fmt_value(unit, v, args.units)}" for v, _ in bodies]
    render_strip([(lab, v) for lab, (_, v) in zip(labels, bodies)], model.faces, args.output,
                 view=args.view, system=system_of(args.units))
    held = ", ".join(f"{k} {_fmt_value(model.attribute(k).unit, v, args.units)}"
                     for k, v in hold.items())
    print(f"wrote {args.output}: {args.attribute} from its 5th to 95th percentile; "
          f"{'held: ' + held if held else 'the others follow the population trend'}",
          file=sys.stderr)
    return 0


def cmd_predict(args) -> int:
    model = ShapeModel.load(args.model)
    given = model.check_values(to_si(model, parse_assignments(args.set), args.units))
    if not given:
        raise BodyShapeError("give what you know with --set NAME=VALUE")
    mean, sd = conditional(model, given)
    pop = survey_conditional(model, given) if args.population else None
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
        u = args.units
        line = f"{a.name:<{width}}  {_fmt_value(a.unit, mean[a.name], u):>10}  " + (
            "     given" if a.name in given else f"{_fmt_value(a.unit, sd[a.name], u):>9}")
        if pop and a.name in pop:
            m, s = pop[a.name]
            line += f"  {_fmt_value(a.unit, m, u):>10}  " + (
                "     given" if a.name in given else f"{_fmt_value(a.unit, s, u):>9}")
        print(line)
    return 0


VIEW_HELP = "camera: front, side (from the left), back or three-quarter (default front)"

EPILOG = """\
examples:
  bodyshape                                   open the slider window
  bodyshape info male                         the bundled male model's attributes
  bodyshape synth --set stature=1.80 --set weight=75 -o body.ply
  bodyshape synth --units cm --set stature=180 --set sex=1 -o body.glb
  bodyshape synth --model female --batch requests.csv -o crowd/
  bodyshape edit scan.ply --set weight=70 --hold stature -o thinner.ply
  bodyshape render --set stature=1.9 --view side -o tall.png
  bodyshape trend weight --model male --hold stature -o weight.png
  bodyshape predict --model female --set stature=1.70
""" + FAMILY_EXAMPLES + """

Values are in metres and kilograms unless --units says otherwise."""


def _sub(sub, name: str, help: str, description: str, **kw) -> argparse.ArgumentParser:
    """A subcommand with its one-line help (in the list) and its description."""
    return sub.add_parser(name, help=help, description=description, **kw)


def _add_output_options(s, batch: bool = False) -> None:
    add_mesh_options(
        s, output="mesh file to write (.ply, .obj, .stl, .glb)"
                   + ("; with --batch, the folder to write" if batch else ""),
        format_help="mesh format (default: from the file name"
                    + ("; ply for --batch)" if batch else ")"),
        resolution_default=None,
        resolution_help="template resolution (13k vertices) or one Loop subdivision (53k), "
                        "measured (and, with --exact, met) as written (default: base; for "
                        "edit, the individual's own)",
        rig_help="skeleton and skin weights in a .glb (default none); other formats only "
                 "take the pose it makes")


def _add_model_options(s, csv: bool = False, exact: bool = True) -> None:
    add_model(s)
    s.add_argument("--set", action="append", metavar="NAME=VALUE",
                   help="attribute value (metres, kilograms; see --units); repeatable")
    add_units(s, "m", "unit of the lengths given with --set"
                      + (" or in the CSV" if csv else "")
                      + " (default m); with in, weights are in pounds and tables show "
                        "inches and pounds, else cm and kg; a value may carry its own "
                        "unit: 180cm, 165lb")
    if exact:      # predict makes no body: an --exact there would change nothing
        add_exact(s)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="bodyshape",
        description="Synthesize and measure 3D human bodies from anthropometric measurements "
                    "(Allen, Curless & Popovic 2004). Without a command, opens the window.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    s = _sub(sub, "measure", "print the measurements of a mesh in template topology",
             "Measure a body mesh with the template's vertices (an export, a fitted scan): "
             "every measurement of the vocabulary (heights, lengths, breadths, girths, "
             "surface lengths and weight), grouped by body part, in cm and kg (inches and "
             "pounds with --units in; SI with --json).")
    s.add_argument("mesh", help="OBJ, PLY, STL or GLB mesh with the template's vertices")
    s.add_argument("--json", action="store_true",
                   help="one JSON object, name to value in SI units (m, kg)")
    add_units(s, None, "show lengths in this unit (default cm), and weight in pounds "
                       "with in, else kg")
    s.set_defaults(func=cmd_measure)

    s = _sub(sub, "gui", "open the slider window (the default without a command)",
             "Open the window: a live 3D body and one slider per attribute, optionally "
             "starting from an individual's mesh.")
    s.add_argument("--model", default=None,
                   help="model file or bundled name (male, female, all; default all)")
    s.add_argument("individual", nargs="?",
                   help="start from this mesh (template topology; a raw scan, any pose, no "
                        "markers, is fitted first)")
    s.set_defaults(func=cmd_gui)

    s = _sub(sub, "info", "describe a model file",
             "Describe a model: its population, size, provenance and each attribute's "
             "5th-95th percentile range.")
    s.add_argument("model", nargs="?", default=None,
                   help="model file or bundled name (male, female, all; default all)")
    s.set_defaults(func=cmd_info)

    s = _sub(sub, "synth", "synthesize a body (or one per CSV row) from measurements",
             "Synthesize the body with the given measurements (the others follow the "
             "population trend) and print requested against achieved values; with --batch, "
             "one body per CSV row into a folder, with achieved.csv.")
    _add_model_options(s, csv=True)
    s.add_argument("--others", choices=("trend", "mean"), default="trend",
                   help="attributes not given follow the population trend (default) or sit "
                        "at the mean")
    s.add_argument("--batch", metavar="REQUESTS.csv",
                   help="one body per row: optional id column, a column per attribute")
    s.add_argument("--force", action="store_true", help="with --batch: replace a non-empty -o")
    _add_output_options(s, batch=True)
    s.set_defaults(func=cmd_synth)

    s = _sub(sub, "edit", "change an individual's measurements",
             "Change some measurements of a body in template topology, keeping its own "
             "detail: held attributes stay, the others follow the population trend.")
    s.add_argument("individual", help="mesh in template topology (a fitted scan, an export)")
    _add_model_options(s)
    s.add_argument("--hold", metavar="A,B,...",
                   help="attributes to keep at their current values (others follow the trend)")
    _add_output_options(s)
    s.set_defaults(func=cmd_edit)

    s = _sub(sub, "render", "draw a body off screen into a PNG",
             "Draw a synthesized body (from --set values) or a mesh into a PNG, without a "
             "window, with a height ruler.")
    _add_model_options(s)
    s.add_argument("--mesh", help="render this mesh (template topology) instead of --set values")
    add_view(s, VIEW_HELP)
    s.add_argument("--size", default="800x900", help="image size WIDTHxHEIGHT (default 800x900)")
    s.add_argument("--no-ruler", action="store_true", help="leave out the height ruler")
    add_pose(s, "a-pose (default), t-pose, seated or a pose file FILE.json")
    s.add_argument("-o", "--output", required=True, help="PNG to write")
    s.set_defaults(func=cmd_render)

    s = _sub(sub, "trend", "a strip of bodies along one attribute (Fig. 3 of the paper)",
             "Render bodies side by side as one attribute goes from its 5th to its 95th "
             "percentile: held attributes stay fixed, the others follow the population trend.")
    s.add_argument("attribute", help="the attribute varied from its 5th to 95th percentile")
    _add_model_options(s)
    s.add_argument("--hold", metavar="A,B,...",
                   help="attributes held (at their --set value, else the mean); the others "
                        "follow the population trend")
    s.add_argument("-n", type=int, default=5, help="bodies in the strip (default 5)")
    add_view(s, VIEW_HELP)
    s.add_argument("-o", "--output", required=True, help="PNG to write")
    s.set_defaults(func=cmd_trend)

    s = _sub(sub, "predict", "the typical values of every attribute given some",
             "Given some attributes, print the expected value and standard deviation of "
             "every other one in the model's population (optionally the survey's own): "
             "what 'synth' makes the others measure.")
    _add_model_options(s, exact=False)
    s.add_argument("--population", action="store_true",
                   help="also print the survey's own conditional statistics (per-sex models)")
    s.add_argument("--json", action="store_true", help="one JSON object")
    s.set_defaults(func=cmd_predict)
    add_family_commands(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    # Without a display, VTK renders through EGL; saying so up front skips a
    # harmless "bad X server connection" warning.
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s: %(message)s")
    if args.command is None:
        # The window, as 'bodyshape gui' opens it (and its errors alike).
        args.func, args.model, args.individual = cmd_gui, None, None
    return run_command("bodyshape", args.func, args)


if __name__ == "__main__":
    sys.exit(main())
