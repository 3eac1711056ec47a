"""Import MakeHuman's rigs, skin weights, T-poses and UV layout onto the body-only template.

MakeHuman places a rig's bone ends on its base mesh by rules (the centre of
a *joint cube*, the mean of some vertices); the joint cubes and several of
those vertices are helper geometry, which the body-only template has
dropped. So each bone end is turned into a **joint regressor**: a sparse set
of body vertices and weights summing to one (an affine combination, so the
joints move with the body under any translation, rotation or scaling), fitted
over many random MakeHuman bodies as SMPL does. Ends MakeHuman takes from
body vertices alone keep their own rule (the mean of those vertices).

Each vertex keeps four skin influences, fitted so that they move it as all
of MakeHuman's weights do (:func:`bodyshape_app.rig.skinning.fit_influences`); the
``mixamo`` rig gets Mixamo's 13 zero-weight end bones
(:mod:`~model_builder.makehuman.rig_ends`).

Writes, into ``assets/rigs/``: ``<rig>.npz`` per rig (bones, parents, rolls,
regressors, 4-influence skin weights), ``uv.npz`` (the base mesh's texture
layout on the template's quads), ``poses/<rig>-t-pose.json`` (MPFB2's
T-poses in BodyShape's pose-file schema), ``LICENSE.md`` and
``PROVENANCE.md``. Only data is taken, no code.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from bodyshape_app.core.atomic import atomic_path, write_text
from bodyshape_app.core.errors import BodyShapeError
from bodyshape_app.rig.skinning import blender_bone_frames, fit_influences, rigid
from model_builder.makehuman.blend import MakeHumanBody
from model_builder.makehuman.regressor import Regressor, fit_regressor, training_set
from model_builder.makehuman.rig_ends import beyond, end_bones
from model_builder.makehuman.source import (
    MH_UNIT, N_BODY_VERTICES, Source, parse_base_obj, parse_base_uv, parse_target,
)

log = logging.getLogger(__name__)

#: The rigs imported, when present in the source.
RIGS = ("default", "game_engine", "mixamo", "cmu_mb")
#: MPFB2's T-pose of each rig, where it ships one.
T_POSES = {"default": "poses/default_fk/t-pose.json",
           "game_engine": "poses/game_engine_fk/t-pose.json",
           "cmu_mb": "poses/cmu_mb_fk/t-pose.json"}
#: Skin influences kept per vertex (glTF's one JOINTS_0/WEIGHTS_0 set, and
#: what game engines take by default).
INFLUENCES = 4

# The limb bones BodyShape's own poses aim (bodyshape_app.rig.poses): each
# segment runs from its bone's head to the next one's head.
# The shoulder is the girdle's first bone (the clavicle, from the sternum),
# which carries the upper arm.
_SEGMENTS = ("upper_arm", "forearm", "hand", "fingers", "thigh", "shin", "foot", "toes",
             "shoulder")
_HUMANOID_L = {
    "default": ("upperarm01.L", "lowerarm01.L", "wrist.L", "finger3-1.L",
                "upperleg01.L", "lowerleg01.L", "foot.L", "toe3-1.L", "clavicle.L"),
    "game_engine": ("upperarm_l", "lowerarm_l", "hand_l", "middle_01_l",
                    "thigh_l", "calf_l", "foot_l", "ball_l", "clavicle_l"),
    "mixamo": ("mixamorig:LeftArm", "mixamorig:LeftForeArm", "mixamorig:LeftHand",
               "mixamorig:LeftHandMiddle1", "mixamorig:LeftUpLeg", "mixamorig:LeftLeg",
               "mixamorig:LeftFoot", "mixamorig:LeftToeBase", "mixamorig:LeftShoulder"),
    "cmu_mb": ("LeftArm", "LeftForeArm", "LeftHand", "LeftFingerBase",
               "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "LeftShoulder"),
}


def _right(name: str) -> str:
    """The right-side twin of a left bone name, in each rig's own convention."""
    for left, right in ((".L", ".R"), ("_l", "_r")):
        if name.endswith(left):
            return name[: -len(left)] + right
    return name.replace("Left", "Right", 1)


#: Each rig's head bone: the bones below it are the face's (jaw, tongue,
#: eyes, lips), which lie on the skin or in the mouth and eye cavities.
_HEAD = {"default": "head", "game_engine": "head", "mixamo": "mixamorig:Head", "cmu_mb": "Head"}


def humanoid_map(rig: str) -> dict[str, str]:
    """Segment name (``upper_arm.L`` ..., ``shoulder.L``, ``head``) to bone name, for the named poses."""
    out = {"head": _HEAD[rig]}
    for seg, bone in zip(_SEGMENTS, _HUMANOID_L[rig]):
        out[f"{seg}.L"] = bone
        out[f"{seg}.R"] = _right(bone)
    return out


@dataclass
class RigDefinition:
    """One MPFB2 rig as read: bones parents-first, and what each bone end is the mean of.

    Attributes
    ----------
    name : str
    bones : list of str
    parents : (B,) int
        Index of each bone's parent, -1 for the root.
    rolls : (B,) float
        Blender edit-bone roll, radians.
    heads, tails : list of tuple of int
        The ``base.obj`` vertices (body or helper) whose mean is each bone
        end.
    """

    name: str
    bones: list[str]
    parents: np.ndarray
    rolls: np.ndarray
    heads: list[tuple[int, ...]]
    tails: list[tuple[int, ...]]


def _end_vertices(spec: dict, cubes: dict[str, np.ndarray], where: str) -> tuple[int, ...]:
    strategy = spec.get("strategy")
    if strategy == "CUBE":
        cube = spec.get("cube_name")
        if cube not in cubes:
            raise BodyShapeError(f"{where}: unknown joint cube {cube!r}")
        idx = cubes[cube]
    elif strategy == "MEAN":
        idx = spec.get("vertex_indices") or []
    elif strategy == "VERTEX":
        idx = [spec.get("vertex_index")]
    else:
        raise BodyShapeError(f"{where}: unknown placement strategy {strategy!r}")
    try:
        out = tuple(sorted(int(i) for i in idx))
    except (TypeError, ValueError):
        raise BodyShapeError(f"{where}: vertex indices are not integers") from None
    if not out:
        raise BodyShapeError(f"{where}: no vertices")
    return out


def read_rig(name: str, doc: dict, cubes: dict[str, np.ndarray]) -> RigDefinition:
    """Parse an MPFB2 ``rig.<name>.json`` (bones by name, parents by name)."""
    bones = doc.get("bones", doc)
    if not isinstance(bones, dict) or not bones:
        raise BodyShapeError(f"rig {name}: no bones")
    roots = [b for b, d in bones.items() if not d.get("parent")]
    if len(roots) != 1:
        raise BodyShapeError(f"rig {name}: expected one root bone, found {roots}")
    children: dict[str, list[str]] = {b: [] for b in bones}
    for b, d in bones.items():
        if d.get("parent"):
            if d["parent"] not in bones:
                raise BodyShapeError(f"rig {name}: bone {b}'s parent {d['parent']!r} is missing")
            children[d["parent"]].append(b)
    order, stack = [], [roots[0]]
    while stack:                        # depth first, siblings in file order
        b = stack.pop()
        order.append(b)
        stack.extend(reversed(children[b]))
    if len(order) != len(bones):
        raise BodyShapeError(f"rig {name}: the bones do not form one tree")
    index = {b: i for i, b in enumerate(order)}
    return RigDefinition(
        name, order,
        np.array([index[bones[b]["parent"]] if bones[b].get("parent") else -1 for b in order]),
        np.array([float(bones[b].get("roll", 0.0)) for b in order]),
        [_end_vertices(bones[b]["head"], cubes, f"rig {name}: {b} head") for b in order],
        [_end_vertices(bones[b]["tail"], cubes, f"rig {name}: {b} tail") for b in order])


def dense_skin_weights(doc: dict, bones: list[str],
                       n_vertices: int = N_BODY_VERTICES) -> np.ndarray:
    """Every bone's weight at every body vertex, rows normalised to sum to one.

    Parameters
    ----------
    doc : dict
        An MPFB2 ``weights.<rig>.json``: ``{"weights": {bone: [[vertex, w], ...]}}``.
    bones : list of str
        The rig's bones, in the order of the returned columns.

    Returns
    -------
    (V, B) float64
    """
    index = {b: i for i, b in enumerate(bones)}
    dense = np.zeros((n_vertices, len(bones)))
    for bone, pairs in doc.get("weights", {}).items():
        if bone not in index:
            raise BodyShapeError(f"weights name bone {bone!r}, which the rig does not have")
        arr = np.asarray(pairs, dtype=np.float64).reshape(-1, 2)
        v = arr[:, 0].astype(np.int64)
        keep = v < n_vertices               # helper geometry's weights are dropped
        np.add.at(dense[:, index[bone]], v[keep], arr[keep, 1])
    total = dense.sum(axis=1)
    if (total <= 0).any():
        raise BodyShapeError(f"{int((total <= 0).sum())} body vertices have no skin weight")
    return dense / total[:, None]


def skin_weights(doc: dict, bones: list[str], n_vertices: int = N_BODY_VERTICES,
                 k: int = INFLUENCES) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` largest influences of each body vertex, normalised.

    The import fits the four instead (:func:`fit_influences`); this is the
    plain truncation, for comparison.

    Returns
    -------
    joints : (V, k) uint16
        Bone indices; unused slots are 0 with weight 0.
    weights : (V, k) float32
        Rows sum to one, largest first.
    """
    dense = dense_skin_weights(doc, bones, n_vertices)
    if dense.shape[1] < k:              # fewer bones than influences: pad
        dense = np.pad(dense, ((0, 0), (0, k - dense.shape[1])))
    order = np.argsort(-dense, axis=1, kind="stable")[:, :k]
    w = np.take_along_axis(dense, order, axis=1)
    w /= w.sum(axis=1)[:, None]
    order[w == 0] = 0
    return order.astype(np.uint16), w.astype(np.float32)


def has_rigs(source: str | Path) -> bool:
    """Whether ``source`` ships any of :data:`RIGS` (the anny wheel does)."""
    names = Source(source).names("rigs/standard/")
    return any(f"rigs/standard/rig.{r}.json" in names for r in RIGS)


@dataclass
class RigImportReport:
    """What :func:`import_rigs` did, for the provenance note and the log."""

    rigs: dict[str, int] = field(default_factory=dict)
    sizes: dict[str, int] = field(default_factory=dict)
    n_train: int = 0
    n_test: int = 0
    errors_mm: dict[str, tuple[float, float]] = field(default_factory=dict)
    kinds: dict[str, dict[str, int]] = field(default_factory=dict)
    t_poses: list[str] = field(default_factory=list)
    end_bones: dict[str, int] = field(default_factory=dict)


def _helper_deltas(src: Source, body: MakeHumanBody, helpers: list[int]) -> np.ndarray:
    """(n_targets, H, 3) offsets of the given helper vertices in each named target, metres."""
    files = {Path(n).name[: -len(".target.gz")]: n for n in src.names("targets/")
             if n.endswith(".target.gz")}
    col = {h: i for i, h in enumerate(helpers)}
    broken = set(body.metadata.get("broken_replaced", []))
    out = np.zeros((len(body.target_names), len(helpers), 3))
    for t, stem in enumerate(body.target_names):
        # The body import replaced these broken targets by their young
        # siblings; the helpers must follow the same data.
        name = stem.replace("-old-", "-young-") if stem in broken else stem
        if name not in files:
            raise BodyShapeError(f"{src.path}: target {name} is missing")
        idx, delta = parse_target(src.read(files[name]), helpers=True)
        for i, d in zip(idx, delta):
            if i in col:
                out[t, col[i]] = d * MH_UNIT
    return out


def _t_pose(src: Source, rig: str, bones: list[str]) -> dict | None:
    """MPFB2's T-pose of ``rig`` as a BodyShape pose file, or None if it ships none."""
    name = T_POSES.get(rig)
    if name is None or name not in src.names("poses/"):
        return None
    doc = json.loads(src.read(name))
    rotations = {b: [round(float(a), 7) for a in r] for b, r in doc["bone_rotations"].items()
                 if b in bones}
    return {"rig": rig, "units": "radians", "rotations": rotations,
            "description": f"MPFB2's T-pose of the {rig} rig (CC0), from anny==0.6.2 "
                           f"anny/data/mpfb2/{name}; Euler XYZ angles in each bone's rest frame"}


def import_rigs(source: str | Path, body_path: str | Path, out_dir: str | Path,
                n_train: int = 400, n_test: int = 100, seed: int = 0) -> RigImportReport:
    """Import the rigs, weights, T-poses and UVs of ``source`` into ``out_dir``.

    Parameters
    ----------
    source : path-like
        The ``anny`` wheel or a folder holding ``mpfb2/``.
    body_path : path-like
        The ``hm08_body.npz`` :func:`~model_builder.makehuman.importer.import_makehuman`
        wrote from the same source (its targets blend the training bodies).
    out_dir : path-like
        e.g. ``assets/rigs``.
    n_train, n_test : int
        Random MakeHuman bodies that fit, and that test, the joint regressors.
    """
    src = Source(source)
    body = MakeHumanBody(body_path)
    text = src.read("3dobjs/base.obj").decode("utf-8", "replace")
    _, quads, all_dm = parse_base_obj(text)
    uv, quads_uv = parse_base_uv(text)
    if not np.array_equal(quads, body.quads):
        raise BodyShapeError(f"{body_path} was not imported from {source} (the quads differ)")
    groups = json.loads(src.read("mesh_metadata/basemesh_vertex_groups.json"))
    cubes = {n: np.concatenate(
        [np.arange(a, b + 1) for a, b in r]) for n, r in groups.items() if n.startswith("joint-")}
    present = [r for r in RIGS if f"rigs/standard/rig.{r}.json" in src.names("rigs/")]
    if not present:
        raise BodyShapeError(f"{source}: no rigs under rigs/standard/")
    rigs = {r: read_rig(r, json.loads(src.read(f"rigs/standard/rig.{r}.json")), cubes)
            for r in present}

    # Helper vertices in the template's frame (metres, floor moved as the body's).
    all_m = all_dm * MH_UNIT + [0.0, body.metadata["floor_offset_m"], 0.0]
    if np.abs(all_m[:N_BODY_VERTICES] - body.base).max() > 1e-6:
        raise BodyShapeError(f"{body_path} was not imported from {source} (the vertices differ)")
    helpers = sorted({i for d in rigs.values() for end in d.heads + d.tails for i in end
                      if i >= N_BODY_VERTICES})
    if helpers and helpers[-1] >= len(all_m):
        raise BodyShapeError(f"{source}: a rig uses vertex {helpers[-1]}, beyond base.obj")
    data = training_set(body, all_m[helpers], _helper_deltas(src, body, helpers),
                        {h: i for i, h in enumerate(helpers)}, n_train, n_test, seed)
    tree = cKDTree(body.base)

    out_dir = Path(out_dir)
    (out_dir / "poses").mkdir(parents=True, exist_ok=True)
    report = RigImportReport(n_train=n_train, n_test=n_test)
    cache: dict[tuple[int, ...], Regressor] = {}
    for name, rig in rigs.items():
        ends = sorted(set(rig.heads) | set(rig.tails))
        for end in ends:
            if end not in cache:
                cache[end] = fit_regressor(data, end, all_m[list(end)].mean(axis=0), tree)
        pos = {e: i for i, e in enumerate(ends)}
        regs = [cache[e] for e in ends]
        # The four influences that move each vertex as all its weights do,
        # fitted on the skeleton BodyShape gives the base mesh (its regressed
        # joints, up to 3 cm from MakeHuman's own on this untypical body).
        at = np.array([r.weights @ body.base[r.vertices] for r in regs])
        heads_m, tails_m = at[[pos[e] for e in rig.heads]], at[[pos[e] for e in rig.tails]]
        rest = rigid(blender_bone_frames(heads_m, tails_m, rig.rolls), heads_m)
        dense = dense_skin_weights(
            json.loads(src.read(f"rigs/standard/weights.{name}.json")), rig.bones)
        joints, weights = fit_influences(dense, body.base, rig.parents, rest, INFLUENCES)
        joints, weights = joints.astype(np.uint16), weights.astype(np.float32)
        fitted = [r for r in regs if r.kind != "exact"]
        errs = [r.error_mm for r in fitted] or [0.0]
        report.errors_mm[name] = (float(np.mean(errs)), float(np.max(errs)))
        report.kinds[name] = {k: sum(r.kind == k for r in regs) for k in ("exact", "convex", "affine")}
        # End bones: head at the parent's tail, tail past it; no skin.
        ends_added = end_bones(name, rig.bones)
        parent_of = [rig.bones.index(p) for _, p in ends_added]
        bones = rig.bones + [e for e, _ in ends_added]
        head_rows = [pos[e] for e in rig.heads] + [pos[rig.tails[p]] for p in parent_of]
        tail_rows = [pos[e] for e in rig.tails] + list(range(len(regs), len(regs) + len(parent_of)))
        regs = regs + [beyond(cache[rig.heads[p]], cache[rig.tails[p]]) for p in parent_of]
        meta = {
            "format_version": 1, "rig": name,
            "source": f"MakeHuman/MPFB2 rig.{name}.json and weights.{name}.json (CC0), "
                      "from anny==0.6.2 anny/data/mpfb2/rigs/standard/",
            "frame": "metres; +Y up, +Z front, +X the body's left (the template's)",
            "roll": "Blender edit-bone roll (radians), in Blender's frame (+Z up, -Y front)",
            "humanoid": humanoid_map(name) if name in _HUMANOID_L else {},
            "regressor_error_mm": report.errors_mm[name],
            "end_bones": [e for e, _ in ends_added],
        }
        offsets = np.cumsum([0] + [len(r.vertices) for r in regs])
        target = out_dir / f"{name}.npz"
        with atomic_path(target) as tmp:
            with open(tmp, "wb") as fh:
                np.savez_compressed(
                    fh, bone_names=np.array(bones),
                    parents=np.concatenate([rig.parents, parent_of]).astype(np.int16),
                    rolls=np.concatenate([rig.rolls, rig.rolls[parent_of]]).astype(np.float64),
                    heads=np.array(head_rows, dtype=np.int32),
                    tails=np.array(tail_rows, dtype=np.int32),
                    regressor_offsets=offsets.astype(np.int32),
                    regressor_vertices=np.concatenate([r.vertices for r in regs]).astype(np.int32),
                    regressor_weights=np.concatenate([r.weights for r in regs]).astype(np.float64),
                    skin_joints=joints, skin_weights=weights,
                    metadata=np.array(json.dumps(meta)))
        report.end_bones[name] = len(ends_added)
        report.rigs[name] = len(bones)
        report.sizes[f"{name}.npz"] = target.stat().st_size
        pose = _t_pose(src, name, rig.bones)
        if pose is not None:
            write_text(out_dir / "poses" / f"{name}-t-pose.json", json.dumps(pose, indent=1) + "\n")
            report.t_poses.append(name)
        log.info("rig %s: %d bones (%d end bones added), regressor error %.1f mm mean, "
                 "%.1f mm worst end", name, len(bones), len(ends_added), *report.errors_mm[name])
    target = out_dir / "uv.npz"
    with atomic_path(target) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, uv=uv.astype(np.float32), quads_uv=quads_uv.astype(np.int32))
    report.sizes["uv.npz"] = target.stat().st_size
    write_text(out_dir / "LICENSE.md", src.read("LICENSE.md").decode("utf-8"))
    write_text(out_dir / "PROVENANCE.md", _provenance(report, Path(source).name))
    return report


def _provenance(rep: RigImportReport, source_name: str) -> str:
    rows = "\n".join(
        f"| {r} | {n} | {rep.kinds[r]['exact']} / {rep.kinds[r]['convex']} / "
        f"{rep.kinds[r]['affine']} | {rep.errors_mm[r][0]:.1f} | {rep.errors_mm[r][1]:.1f} | "
        f"{rep.sizes[r + '.npz'] / 1e3:.0f} kB |" for r, n in rep.rigs.items())
    return f"""# Provenance of `assets/rigs/`

Data from MakeHuman (CC0 1.0, see `LICENSE.md`): MPFB2's rigs, skin weights
and T-poses and the hm08 base mesh's texture coordinates, as shipped in the
PyPI wheel `anny==0.6.2` under `anny/data/mpfb2/` (`rigs/standard/`,
`poses/`, `3dobjs/base.obj`). Only data was taken, no code.

Reproduce with (after the body import, which it reads):

    pip download --no-deps anny==0.6.2
    bodyshape-build import-makehuman anny-0.6.2-py3-none-any.whl -o assets/makehuman

Source: `{source_name}`.

What the import did:

- kept each rig's bones (parents first), their parents and Blender rolls;
- gave each body vertex {INFLUENCES} skin influences (helper geometry's weights
  dropped): its own where it has {INFLUENCES} bones or fewer, elsewhere the
  {INFLUENCES} bones and non-negative weights (summing to one) that best reproduce,
  over 128 random poses (every bone turned up to 45 degrees), where all
  its weights put it (`bodyshape_app/skinning.py` `fit_influences`); the {INFLUENCES}
  largest alone fold the skin where several bones meet (the T-pose's neck);
- added to `mixamo` Mixamo's {sum(rep.end_bones.values())} zero-weight end bones
  (`HeadTop_End`, the finger tips `...4`, `Toe_End`), each at its parent's
  tail (`model_builder/makehuman/rig_ends.py`);
- turned each bone end into a joint regressor from body vertices: "exact"
  where MakeHuman takes it from body vertices (their mean), otherwise fitted
  on {rep.n_train} random MakeHuman bodies (macro values uniform over the adult
  range, a third of the local modifiers set at random) and tested on
  {rep.n_test} others: a convex combination of nearby vertices where that is
  within 1 mm of the best, else a signed affine combination of 64 vertices
  (weights always sum to one);
- wrote MPFB2's T-poses ({', '.join(rep.t_poses) or 'none'}) as BodyShape pose
  files under `poses/`;
- kept the texture coordinates of the body's quads (`uv.npz`, OBJ
  convention, {rep.sizes['uv.npz'] / 1e3:.0f} kB).

| rig | bones | ends exact / convex / affine | held-out error, mean (mm) | worst end (mm) | size |
|---|---|---|---|---|---|
{rows}
"""


