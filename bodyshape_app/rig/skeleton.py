"""The bundled rigs (``assets/rigs/<name>.npz``) and each body's own skeleton from its vertices."""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.sparse as sp

from ..core.assets_path import asset_path
from ..core.errors import BodyShapeError, short_repr
from .skinning import blender_bone_frames, rigid
from ..mesh.template import load_template

#: The rigs BodyShape ships (MakeHuman/MPFB2's, CC0).
RIG_NAMES = ("default", "game_engine", "mixamo", "cmu_mb")
#: What ``--rig`` accepts: a rig, or none (no skeleton in the file).
RIG_CHOICES = (*RIG_NAMES, "none")


@dataclass(frozen=True)
class Skeleton:
    """One body's bones, in its rest pose.

    Attributes
    ----------
    heads, tails : (B, 3) float64
        Bone ends, metres, the template's frame.
    rest : (B, 4, 4) float64
        Rest world matrix of each bone: its frame (Blender's, from head,
        tail and roll) at its head.
    """

    heads: np.ndarray
    tails: np.ndarray
    rest: np.ndarray

    @property
    def lengths(self) -> np.ndarray:
        """(B,) bone lengths, metres."""
        return np.linalg.norm(self.tails - self.heads, axis=1)


@dataclass(frozen=True, eq=False)
class Rig:
    """A rig: bones, their regressors from body vertices, and skin weights.

    Attributes
    ----------
    name : str
    bone_names : tuple of str
        Parents before children.
    parents : (B,) int64
        -1 for the root.
    rolls : (B,) float64
        Blender rolls, radians.
    regressor : (2B, V) scipy.sparse.csr_matrix
        Rows ``0..B-1`` give the bone heads, ``B..2B-1`` the tails, as
        combinations of body vertices (each row sums to one).
    skin_joints : (V, 4) int64
    skin_weights : (V, 4) float64
        Four influences of each vertex (where MakeHuman gives more, the four
        fitted at import to move it as all of them do), rows summing to one.
    humanoid : dict of str to str
        Limb segment (``upper_arm.L``, ``thigh.R`` ...) to bone name, for
        the named poses.
    """

    name: str
    bone_names: tuple[str, ...]
    parents: np.ndarray
    rolls: np.ndarray
    regressor: sp.csr_matrix
    skin_joints: np.ndarray
    skin_weights: np.ndarray
    humanoid: dict[str, str]

    @property
    def n_bones(self) -> int:
        return len(self.bone_names)

    def bone(self, name: str) -> int:
        """Index of a bone by name; a one-line error names the rig if it has none such."""
        try:
            return self.bone_names.index(name)
        except ValueError:
            # A name from a file may be megabytes long: shown cut short.
            raise BodyShapeError(f"the {self.name} rig has no bone {short_repr(name)}") from None

    def subtree(self, name: str) -> np.ndarray:
        """(B,) bool: the bone ``name`` and every bone below it."""
        inside = np.zeros(self.n_bones, bool)
        inside[self.bone(name)] = True
        for b, p in enumerate(self.parents):     # parents come first
            if p >= 0 and inside[p]:
                inside[b] = True
        return inside

    def dominant_bone(self) -> np.ndarray:
        """(V,) the bone with the largest skin weight at each vertex."""
        return self.skin_joints[np.arange(len(self.skin_joints)),
                                np.argmax(self.skin_weights, axis=1)]

    def skeleton(self, vertices: np.ndarray) -> Skeleton:
        """The skeleton of a body in its rest pose, from its own vertices.

        Parameters
        ----------
        vertices : (V, 3) float
            A body in template topology (base resolution).
        """
        v = np.asarray(vertices, dtype=np.float64)
        if v.shape != (self.regressor.shape[1], 3):
            raise BodyShapeError(f"rig {self.name}: expected ({self.regressor.shape[1]}, 3) "
                                 f"vertices, got {v.shape}")
        ends = self.regressor @ v
        heads, tails = ends[: self.n_bones], ends[self.n_bones:]
        frames = blender_bone_frames(heads, tails, self.rolls)
        return Skeleton(heads, tails, rigid(frames, heads))


def _read(name: str) -> Rig:
    path = asset_path("rigs", f"{name}.npz")
    try:
        with np.load(path, allow_pickle=False) as z:
            names = tuple(str(s) for s in z["bone_names"])
            parents = z["parents"].astype(np.int64)
            rolls = z["rolls"].astype(np.float64)
            heads, tails = z["heads"].astype(np.int64), z["tails"].astype(np.int64)
            offsets = z["regressor_offsets"].astype(np.int64)
            cols = z["regressor_vertices"].astype(np.int64)
            vals = z["regressor_weights"].astype(np.float64)
            joints = z["skin_joints"].astype(np.int64)
            weights = z["skin_weights"].astype(np.float64)
            # Stored as float32; renormalised so the rest pose skins to itself.
            weights /= weights.sum(axis=1, keepdims=True)
            meta = json.loads(str(z["metadata"]))
    except (OSError, KeyError, ValueError) as exc:
        raise BodyShapeError(f"{path}: cannot read the {name} rig ({exc})") from None
    n_vertices = load_template().n_vertices
    B = len(names)
    ok = (len(parents) == len(rolls) == len(heads) == len(tails) == B
          and all(-1 <= p < b for b, p in enumerate(parents))
          and offsets[0] == 0 and offsets[-1] == len(cols) == len(vals)
          and np.all(np.diff(offsets) > 0)
          and heads.min() >= 0 and max(heads.max(), tails.max()) < len(offsets) - 1
          and cols.min() >= 0 and cols.max() < n_vertices
          and joints.shape == weights.shape == (n_vertices, joints.shape[1])
          and joints.min() >= 0 and joints.max() < B)
    if not ok:
        raise BodyShapeError(f"{path}: not a rig for this template (inconsistent arrays)")
    points = sp.csr_matrix((vals, cols, offsets), shape=(len(offsets) - 1, n_vertices))
    if np.abs(np.asarray(points.sum(axis=1)).ravel() - 1).max() > 1e-6:
        raise BodyShapeError(f"{path}: joint regressor rows do not sum to one")
    regressor = sp.vstack([points[heads], points[tails]]).tocsr()
    return Rig(name, names, parents, rolls, regressor, joints, weights,
               dict(meta.get("humanoid", {})))


@lru_cache(maxsize=None)
def load_rig(name: str) -> Rig:
    """A bundled rig by name (:data:`RIG_NAMES`), read and checked once."""
    if name not in RIG_NAMES:
        raise BodyShapeError(f"unknown rig {name!r}; use one of {', '.join(RIG_CHOICES)}")
    return _read(name)


def rig_or_none(name: str | None) -> Rig | None:
    """:func:`load_rig`, or None for ``None`` or ``"none"``."""
    return None if name in (None, "none") else load_rig(name)
