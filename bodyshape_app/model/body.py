"""The Body: a synthesized or edited body's mesh, weights and measurements, and its export."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from ..core.errors import BodyShapeError, short_repr
from ..core.readonly import frozen_array
from ..io.meshes import write_mesh
from ..mesh.subdivision import at_resolution
from ..rig.poses import Pose


@dataclass
class Body:
    """A synthesized or edited body: its mesh, its PCA weights and its measurements.

    Attributes
    ----------
    weights : (k,) float64
    vertices : (V, 3) float64
    requested : dict
        What was asked (SI units).
    achieved : dict
        Every attribute of the result, measured on its mesh where measurable
        (also :attr:`measurements`).
    message : str
        The exact solver's note on requests it could not meet ('' if none).
    faces : (F, 3) int64
        The template's triangles.
    resolution : {"base", "fine"}
        The mesh the body is given as (:meth:`export`'s and
        :meth:`to_trimesh`'s default), and so the one :attr:`achieved`
        measures: at ``"fine"``, its Loop subdivision (which lies a little
        inside the base mesh), met exactly with ``exact``.
    """

    weights: np.ndarray
    vertices: np.ndarray
    requested: dict
    achieved: dict
    message: str = ""
    faces: np.ndarray | None = None
    resolution: str = "base"

    def __post_init__(self):
        # Read-only, as trimesh tracks its arrays: a body's measurements are of
        # these vertices, so changing them in place would make them lie.
        for name in ("weights", "vertices", "faces"):
            setattr(self, name, frozen_array(getattr(self, name)))

    @property
    def measurements(self) -> dict[str, float]:
        """Every attribute of the body, name -> value (SI units)."""
        return self.achieved

    def to_trimesh(self, resolution: str | None = None):
        """The body as a :class:`trimesh.Trimesh` (``"fine"``: one Loop subdivision;
        the body's own :attr:`resolution` by default)."""
        resolution = self.resolution if resolution is None else resolution
        if not isinstance(resolution, str):
            # at_resolution's message would repr it (a ValueError for a huge int).
            raise BodyShapeError(f"unknown resolution {short_repr(resolution)}; use base or fine")
        v, f = at_resolution(self.vertices, self.faces, resolution)
        return trimesh.Trimesh(v, f, process=False)

    def export(self, path: str | Path, resolution: str | None = None, fmt: str | None = None,
               rig: str | None = None, pose=None) -> Path:
        """Write the mesh (OBJ, PLY, STL or GLB, from the suffix or ``fmt``), atomically.

        ``resolution`` is the body's own by default (the mesh its
        measurements are of); make the body at ``resolution="fine"`` for a
        fine file that measures what was asked.

        ``rig`` (``default``, ``game_engine``, ``mixamo``, ``cmu_mb``) puts a
        skeleton and skin into a GLB; ``pose`` (``a-pose``, ``t-pose``,
        ``seated`` or a pose file) poses it (:mod:`bodyshape_app.rig.poses`). The
        measurements stay the rest pose's.

        Raises
        ------
        BodyShapeError
            A path that is not a string or path, an unknown format,
            resolution, rig or pose; a failed write (nothing half-written).
        """
        if not isinstance(path, (str, os.PathLike)):
            raise BodyShapeError(f"export needs a file path, not {short_repr(path)}")
        resolution = self.resolution if resolution is None else resolution
        # The writer compares these with its tables: another type would be a
        # TypeError or AttributeError there, not a message.
        for name, value, kinds in (("resolution", resolution, (str,)),
                                   ("fmt", fmt, (str, type(None))),
                                   ("rig", rig, (str, type(None))),
                                   ("pose", pose, (str, os.PathLike, Pose, type(None)))):
            if not isinstance(value, kinds):
                raise BodyShapeError(f"export: {name} {short_repr(value)} is not a "
                                     f"{' or '.join(k.__name__ for k in kinds)}")
        return write_mesh(path, self.vertices, self.faces, fmt=fmt, resolution=resolution,
                          rig=rig, pose=pose)
