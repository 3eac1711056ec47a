"""A family written: a mesh per manikin, ``family.csv``, the contact sheet; made and written whole.

:func:`make_family` is what ``bodyshape family`` and ``accommodate -o`` do:
the manikins made (:func:`~bodyshape_app.population.family.build_family`)
inside the locked, staged output folder, written, and what the user is told
of them returned (the contact sheet's title, the coverage the manikins span
and whether it falls short of the one asked).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

from threadpoolctl import threadpool_limits

from ..core.errors import BodyShapeError
from ..core.units import fmt
from ..io.meshes import mesh_format, write_mesh
from ..io.output_folder import atomic_dir
from ..render.scene import render_strip
from ..rig.poses import parse_pose, pose_body
from .family import (SEX_INITIAL, KeyPoint, Member, build_family, key_coverage,
                     spanned_coverage)
from .keydims import coverage_radius, mahalanobis, percentile
from .statistics import Population

#: The folder's table and contact sheet.
CSV_NAME, SHEET_NAME = "family.csv", "family.png"
#: A family spans the coverage asked when the radius of the ellipsoid its
#: manikins span is within this share of the one asked (the exact solver's
#: 1 mm and an age met to 0.09 y are far closer; a manikin stopped at the
#: plausibility wall is not).
SPAN_TOLERANCE = 0.01


def key_names(members: Sequence[Member]) -> tuple[str, ...]:
    """The key dimensions of a family, in the order its first member gives them."""
    names: list[str] = []
    for m in members:
        names += [n for n in m.point.values if n not in names]
    return tuple(names)


def member_label(member: Member, system: str = "metric", sexes: bool = False) -> str:
    """A member's contact-sheet label: its role, then each key value as its body measures
    it, the body drawn (the asked one where it has none; ``sexes``: the sex too)."""
    head = (SEX_INITIAL.get(member.sex, member.sex) + " " if sexes else "") + member.point.role
    units = {a.name: a.unit for a in member.model.attributes}
    lines = [fmt(member.measured.get(n, v), units.get(n, "m"), system)
             for n, v in member.point.values.items()]
    return "\n".join([head, *lines])


def contact_sheet(members: Sequence[Member], path, system: str = "metric", title=None,
                  plotter=None, pose=None, rig: str | None = None) -> None:
    """The family side by side on one floor, to scale, each labelled, with a height ruler.

    Parameters
    ----------
    members : sequence of Member
    path : path-like or None
        PNG to write (atomically); None with ``plotter`` (the app's view).
    system : str
        Unit system of the labels and the ruler (``"imperial"``: inches).
    plotter : pyvista.Plotter, optional
        Draw into it instead of an off-screen one.
    pose, rig : optional
        As :func:`write_member` poses the files: each body is drawn so.
    """
    if not members:
        raise BodyShapeError("an empty family has no contact sheet")
    mixed = len({m.sex for m in members}) > 1
    pose = parse_pose(pose)
    bodies = [(member_label(m, system, mixed),
               m.body.vertices if pose.is_rest else pose_body(m.body.vertices, pose, rig).vertices)
              for m in members]
    render_strip(bodies, members[0].model.faces, path, plotter=plotter, ruler=True,
                 title=title, system=system)


def family_table(members: Sequence[Member], population: Population
                 ) -> tuple[list[str], list[list[str]]]:
    """The rows of ``family.csv``: header and one row per member.

    Columns: ``id, sex, role, model, key_dims``, the Mahalanobis distance in
    the key dimensions of the requested and of the measured key values and
    the coverage of the ellipsoid through the measured ones
    (:func:`key_coverage`), then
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
              "key_mahalanobis_measured", "key_coverage_measured"]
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
               num(mahalanobis(population, m.sex, measured_keys)),
               num(key_coverage(population, m.sex, measured_keys))]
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
    into a GLB, ``pose`` poses the body (:mod:`bodyshape_app.rig.poses`); the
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
    contact_sheet(members, Path(folder) / SHEET_NAME, system, title, pose=pose, rig=rig)


def write_family(out_dir: str | Path, members: Sequence[Member], population: Population,
                 fmt: str = "ply", resolution: str = "base", force: bool = False,
                 system: str = "metric", title: str | None = None, rig: str | None = None,
                 pose=None) -> Path:
    """The family folder: ``<id>.<fmt>`` per member, ``family.csv`` and ``family.png``.

    Written whole (:func:`bodyshape_app.io.output_folder.atomic_dir`): a failure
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


@dataclass
class MadeFamily:
    """What :func:`make_family` made and wrote.

    Attributes
    ----------
    members : list of Member
    title : str
        The contact sheet's title, with what falls short said in it.
    span : float or None
        The coverage the manikins' measured key values span (a family's;
        None for points on limits).
    short_of_coverage : bool
        The span falls short of the coverage asked (beyond
        :data:`SPAN_TOLERANCE` of its radius).
    """

    members: list
    title: str
    span: float | None = None
    short_of_coverage: bool = False


def spans_short(span: float | None, coverage: float, d: int) -> bool:
    """Whether a family spanning ``span`` falls short of ``coverage`` in ``d`` key dimensions."""
    return span is not None and span < coverage and (
        span <= 0.0 or coverage_radius(span, d) < (1 - SPAN_TOLERANCE) * coverage_radius(coverage, d))


def make_family(out_dir, points: Sequence[KeyPoint], models: dict, population: Population,
                title: str, coverage: float | None = None, exact: bool = True,
                resolution: str = "base", fmt: str = "ply", rig: str | None = None, pose=None,
                force: bool = False, system: str = "metric",
                progress: Callable[[int, int], None] | None = None) -> MadeFamily:
    """The manikins at ``points`` made and written into ``out_dir``.

    The folder is refused first if it may not be written, and locked and
    staged while the manikins are made (:func:`~bodyshape_app.io.output_folder.atomic_dir`):
    a failure leaves it as it was.  With ``coverage`` (a family's), the
    coverage the manikins span goes into the title; without, the manikins
    short of their limits (stopped at the closest plausible body) do.
    """
    mesh_format(f"x.{fmt}")
    with atomic_dir(out_dir, force=force) as tmp:
        # One BLAS thread, as in the window: the solver's small products are
        # several times slower with threads that contend for a busy core.
        with threadpool_limits(1, user_api="blas"):
            members = build_family(points, models, population, exact=exact, progress=progress,
                                   resolution=resolution)
        short = sum(1 for m in members if m.message)
        if coverage is None and short:
            title += (f"; {short} manikin{'s' if short > 1 else ''} short of "
                      f"{'its limit' if short == 1 else 'their limits'} (closest plausible)")
        span = spanned_coverage(members, population) if coverage is not None else None
        if span is not None:
            title += f"; the manikins span {percent(span)}"
        write_family_files(tmp, members, population, fmt=fmt, resolution=resolution,
                           system=system, title=title, rig=rig, pose=pose)
    d = len(points[0].values) if points else 0
    return MadeFamily(members, title, span,
                      coverage is not None and spans_short(span, coverage, d))


def percent(share: float, like: float | None = None) -> str:
    """``0.9`` -> ``"90.0 %"``; ``0.99996`` -> ``"99.9960 %"``: the digits that tell it
    (or ``like``, shown beside it) from 100 %."""
    digits = max(1, -math.floor(math.log10(max(1.0 - max(share, like or 0.0), 1e-15))) - 1)
    return f"{100 * share:.{min(digits, 12)}f} %"
