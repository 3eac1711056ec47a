"""Manikin families: a body at each key point, every other measurement at its conditional expectation, written as a folder.

A family is a list of :class:`~bodyshape_app.keydims.KeyPoint` (the ends of
a coverage ellipsoid's axes, points around its ellipse, the most likely
points on accommodation limits) made into bodies.  Each member's other
population variables are set to their Gaussian conditional expectation given
its key values (:meth:`bodyshape_app.population.Population.conditional`),
its body is synthesized with the shipped model of its sex, exactly by
default (the key dimensions as hard constraints, the others as near as the
model allows), and :func:`write_family` writes the meshes, ``family.csv``
and a contact sheet (``family.png``: the family side by side on one floor,
to scale).
"""

from __future__ import annotations

import csv
import gc
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

from .errors import LISTED_BY_INFO, BodyShapeError, some_names
from .keydims import KeyPoint, mahalanobis, percentile
from .meshes import mesh_format, write_mesh
from .model import ShapeModel
from .output_dir import atomic_dir
from .population import Population
from .render import check_strip, render_strip
from .synth import Body, synthesize
from .units import fmt

#: The folder's table and contact sheet.
CSV_NAME, SHEET_NAME = "family.csv", "family.png"
#: The sexes of the shipped statistics, in the order a mixed family shows them.
SEXES = ("female", "male")
#: A label's sex, short.
SEX_INITIAL = {"female": "F", "male": "M"}


def family_models(name_or_path: str | Path | None) -> dict[str, ShapeModel]:
    """The model each sex's manikins are made with, by sex.

    Parameters
    ----------
    name_or_path : str or Path or None
        ``"male"`` or ``"female"``: that bundled model; ``"all"`` (or None):
        both bundled per-sex models, each for its own sex; a model file: for
        its own sex (its metadata's), or, for a combined model with a
        ``sex`` attribute, for both sexes.

    Raises
    ------
    BodyShapeError
        For a bad model file, or a combined one without a ``sex`` attribute.
    """
    if name_or_path is None or str(name_or_path) == "all":
        return {sex: ShapeModel.load(sex) for sex in SEXES}
    model = ShapeModel.load(name_or_path)
    sex = str(model.metadata.get("sex"))
    if sex in SEXES:
        return {sex: model}
    if "sex" in model.attribute_names:
        return {s: model for s in SEXES}
    raise BodyShapeError(f"{name_or_path}: the model is of sex {sex!r} and has no sex "
                         "attribute: no manikins of a known sex can be made with it")


def check_dimensions(models: dict[str, ShapeModel], names: Sequence[str]) -> None:
    """Refuse key dimensions a model cannot be asked for.

    Raises
    ------
    BodyShapeError
        Naming the first dimension the model lacks.
    """
    for model in models.values():
        missing = [n for n in names if n not in model.attribute_names]
        if missing:
            raise BodyShapeError(f"the {model.name} model has no attribute {missing[0]!r}: it "
                                 f"cannot make bodies of a given {missing[0]}; its attributes "
                                 f"are {some_names(model.attribute_names, hint=LISTED_BY_INFO)}")


@dataclass
class Member:
    """One manikin of a family.

    Attributes
    ----------
    point : KeyPoint
        Its key values.
    model : ShapeModel
        The model it was made with.
    requested : dict
        Every population variable -> value asked for (SI units): the key
        values, and the others' conditional expectations given them.
    body : Body
        The synthesized body (:func:`bodyshape_app.synth.synthesize`).
    measured : dict
        Every measurement taken on its mesh, and the model's demographic
        attributes (age) predicted from its shape.
    """

    point: KeyPoint
    model: ShapeModel
    requested: dict
    body: Body
    measured: dict

    @property
    def id(self) -> str:
        return self.point.id

    @property
    def sex(self) -> str:
        return self.point.sex

    @property
    def message(self) -> str:
        """The exact solver's note on what it could not meet ('' if all was met)."""
        return self.body.message


def member_request(population: Population, sex: str, key_values: dict) -> dict:
    """Every population variable of ``sex`` at its conditional expectation given ``key_values``.

    Returns
    -------
    dict
        Variable -> SI value; the key ones are ``key_values`` themselves.
    """
    mean, _ = population.conditional(sex, key_values)
    return dict(zip(population.variables, mean.tolist()))


def make_member(point: KeyPoint, model: ShapeModel, population: Population,
                exact: bool = True) -> Member:
    """The manikin at ``point``: its requested values made into a body of ``model``.

    The key dimensions are asked of the model (with ``exact``, met on the
    mesh by :func:`bodyshape_app.solve.solve_exact`); every other
    measurement follows the model's trend in measurement space, the
    conditional expectation given the key ones over its training people.
    ``requested`` records the population's conditional expectation beside
    it.  Asking the solver for all ~60 at once would make it trade the key
    dimensions against measurements the mesh cannot carry.  A combined
    model is asked for the point's sex as well.
    """
    requested = member_request(population, point.sex, point.values)
    values = {n: v for n, v in point.values.items() if n in model.attribute_names}
    if "sex" in model.attribute_names:
        values["sex"] = 1.0 if point.sex == "male" else 0.0
    body = synthesize(model, values, exact=exact, hold=tuple(point.values))
    measured = dict(model.measurer(body.vertices))
    for a in model.attributes:
        if not a.measured:
            measured[a.name] = body.achieved[a.name]
    return Member(point, model, requested, body, measured)


def build_family(points: Sequence[KeyPoint], models: dict[str, ShapeModel],
                 population: Population, exact: bool = True,
                 progress: Callable[[int, int], None] | None = None) -> list[Member]:
    """Every point made into a :class:`Member` with the model of its sex.

    Parameters
    ----------
    points : sequence of KeyPoint
    models : dict of str to ShapeModel
        By sex (:func:`family_models`).
    progress : callable, optional
        Called as ``progress(done, total)`` after each member.
    """
    check_strip(len(points))  # a family too long for its contact sheet, refused first
    out = []
    for i, point in enumerate(points, start=1):
        if point.sex not in models:
            raise BodyShapeError(f"no model for sex {point.sex!r}")
        out.append(make_member(point, models[point.sex], population, exact))
        # trimesh's girth slices are reference cycles (see synthesize_batch).
        gc.collect(1)
        if progress:
            progress(i, len(points))
    return out


def key_names(members: Sequence[Member]) -> tuple[str, ...]:
    """The key dimensions of a family, in the order its first member gives them."""
    names: list[str] = []
    for m in members:
        names += [n for n in m.point.values if n not in names]
    return tuple(names)


def member_label(member: Member, system: str = "metric", sexes: bool = False) -> str:
    """A member's contact-sheet label: its role, then each key value (``sexes``: the sex too)."""
    head = (SEX_INITIAL.get(member.sex, member.sex) + " " if sexes else "") + member.point.role
    units = {a.name: a.unit for a in member.model.attributes}
    lines = [fmt(v, units.get(n, "m"), system) for n, v in member.point.values.items()]
    return "\n".join([head, *lines])


def contact_sheet(members: Sequence[Member], path, system: str = "metric",
                  title: str | None = None, plotter=None) -> None:
    """The family side by side on one floor, to scale, each labelled, with a height ruler.

    Parameters
    ----------
    members : sequence of Member
    path : path-like or None
        PNG to write (atomically); None with ``plotter`` (the app's view).
    system : str
        Unit system of the labels (``"metric"``, ``"imperial"``).
    plotter : pyvista.Plotter, optional
        Draw into it instead of an off-screen one.
    """
    if not members:
        raise BodyShapeError("an empty family has no contact sheet")
    mixed = len({m.sex for m in members}) > 1
    bodies = [(member_label(m, system, mixed), m.body.vertices) for m in members]
    render_strip(bodies, members[0].model.faces, path, plotter=plotter, ruler=True,
                 title=title)


def family_table(members: Sequence[Member], population: Population
                 ) -> tuple[list[str], list[list[str]]]:
    """The rows of ``family.csv``: header and one row per member.

    Columns: ``id, sex, role, model, key_dims``, the Mahalanobis distance in
    the key dimensions of the requested and of the measured key values, then
    for every variable (the population's, then any other measurement of the
    meshes) ``NAME_requested``, ``NAME_measured`` (``NAME_predicted`` for a
    demographic such as age, predicted from the shape) and
    ``NAME_percentile``: the percentile (0-100) of the measured (else the
    requested) value among the member's sex, under the normal of the shipped
    statistics.  Blank: not requested, not measurable, or no statistics.
    """
    keys = key_names(members)
    names = list(population.variables)
    for m in members:
        names += [n for n in m.measured if n not in names]
    demographic = {a.name for m in members for a in m.model.attributes if not a.measured}
    header = ["id", "sex", "role", "model", "key_dims", "key_mahalanobis_requested",
              "key_mahalanobis_measured"]
    for n in names:
        header += [f"{n}_requested", f"{n}_predicted" if n in demographic else f"{n}_measured",
                   f"{n}_percentile"]

    def num(x) -> str:
        return "" if x is None else f"{x:.6g}"

    rows = []
    for m in members:
        measured_keys = {n: m.measured.get(n, m.point.values[n]) for n in m.point.values}
        row = [m.id, m.sex, m.point.role, m.model.name, "+".join(keys),
               num(mahalanobis(population, m.sex, m.point.values)),
               num(mahalanobis(population, m.sex, measured_keys))]
        for n in names:
            req, got = m.requested.get(n), m.measured.get(n)
            value = got if got is not None else req
            pct = (percentile(population, m.sex, n, value)
                   if n in population.variables and value is not None else None)
            row += [num(req), num(got), num(pct)]
        rows.append(row)
    return header, rows


def write_member(path: str | Path, member: Member, fmt: str | None = None,
                 resolution: str = "base", rig: str | None = None, pose=None) -> Path:
    """Write one member's mesh (OBJ, PLY, STL or GLB), atomically.

    The one place a member becomes a file: ``rig`` puts a skeleton and skin
    into a GLB, ``pose`` poses the body (:mod:`bodyshape_app.poses`); the
    member's measurements stay its rest pose's.
    """
    return write_mesh(path, member.body.vertices, member.model.faces, fmt=fmt,
                      resolution=resolution, rig=rig, pose=pose)


def write_family_files(folder: Path, members: Sequence[Member], population: Population,
                       fmt: str = "ply", resolution: str = "base", system: str = "metric",
                       title: str | None = None, rig: str | None = None, pose=None) -> None:
    """Write the family's files into an existing (staging) ``folder``; see :func:`write_family`."""
    fmt = mesh_format(f"x.{fmt}")
    header, rows = family_table(members, population)
    for m in members:
        write_member(Path(folder) / f"{m.id}.{fmt}", m, resolution=resolution, rig=rig,
                     pose=pose)
    with open(Path(folder) / CSV_NAME, "w", encoding="utf-8", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(header)
        writer.writerows(rows)
    contact_sheet(members, Path(folder) / SHEET_NAME, system, title)


def write_family(out_dir: str | Path, members: Sequence[Member], population: Population,
                 fmt: str = "ply", resolution: str = "base", force: bool = False,
                 system: str = "metric", title: str | None = None, rig: str | None = None,
                 pose=None) -> Path:
    """The family folder: ``<id>.<fmt>`` per member, ``family.csv`` and ``family.png``.

    Written whole (:func:`bodyshape_app.output_dir.atomic_dir`): a failure
    leaves ``out_dir`` as it was.

    Parameters
    ----------
    out_dir : path-like
    members : sequence of Member
    population : Population
        The statistics the members' percentiles and distances are taken in.
    fmt : str
        Mesh format: ply, obj, stl or glb.
    resolution : {"base", "fine"}
    force : bool
        Replace an earlier BodyShape output folder.
    system : str
        Unit system of the contact sheet's labels.
    title : str, optional
        The contact sheet's title.
    rig, pose : optional
        As :func:`write_member` takes them.
    """
    mesh_format(f"x.{fmt}")
    with atomic_dir(out_dir, force=force) as tmp:
        write_family_files(tmp, members, population, fmt, resolution, system, title,
                           rig=rig, pose=pose)
    return Path(out_dir)
