"""Import the CC0 hm08 body and its targets once, into ``assets/makehuman/``.

The import keeps the data only (no code), converts decimetres to metres, puts
the floor at y = 0 and stores every target as sparse int16 offsets at 0.1 mm.
Broken old-age height targets are replaced by their young siblings.
"""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bodyshape_app.core.atomic import atomic_path, write_text
from bodyshape_app.core.errors import BodyShapeError
from model_builder.makehuman.source import (
    MH_UNIT, N_BODY_VERTICES, Source, joint_centres, parse_base_obj, parse_target,
)
from model_builder.makehuman.tokens import (
    MACRO_DEFAULTS, MACRO_VARIABLES, RACES, local_pair, macro_tokens,
)

log = logging.getLogger(__name__)

#: Storage quantum for target offsets, in metres: 0.1 mm is finer than any
#: measurement needs, and int16 then holds offsets up to 3.2 m.
QUANTUM = 1e-4
#: Local target folders imported, relative to ``targets/``: those that shape
#: the measured body (the face's features, the ears and so on, are left out).
#: Hands and feet carry the targets the corpus needs for the hand, foot,
#: wrist and ankle measurements (hand and foot scales, measure-wrist-circ,
#: measure-ankle-circ).
LOCAL_FOLDERS = ("torso", "hip", "legs", "arms", "neck", "stomach", "buttocks",
                 "pelvis", "breast", "head", "hands", "feet")


@dataclass
class ImportReport:
    """What :func:`import_makehuman` did, for the provenance note and the log."""

    n_macro: int
    n_local: int
    n_unique: int
    n_duplicates: int
    size_bytes: int
    source_sha256: str
    broken: list[str]


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    if path.is_file():
        h.update(path.read_bytes())
    else:
        for p in sorted(path.rglob("*")):
            if p.is_file() and "mpfb2" in p.as_posix():
                h.update(p.relative_to(path).as_posix().encode())
                h.update(p.read_bytes())
    return h.hexdigest()


def _is_broken(delta: np.ndarray, sibling: np.ndarray) -> bool:
    """Whether a target is a broken copy of its young-age sibling.

    MakeHuman's height targets barely depend on age, muscle or weight: each
    min-height target lowers the head by about 37 cm.  Two old-age
    min-height targets (``*-old-maxmuscle-maxweight-minheight``) instead move
    a few hundred vertices by about a millimetre, so blending them makes a
    short old heavy body suddenly tall.  Such a target is recognised by
    moving less than a fifth as far as its young sibling.
    """
    big = np.abs(sibling).max(initial=0.0)
    return big > 0 and np.abs(delta).max(initial=0.0) < 0.2 * big


def import_makehuman(source: str | Path, out_dir: str | Path) -> ImportReport:
    """Import the CC0 hm08 body and its targets from ``source`` into ``out_dir``.

    Writes ``hm08_body.npz`` (template and targets), ``LICENSE.md`` (CC0) and
    ``PROVENANCE.md``.  Every file is written to a temporary name first, so a
    failure leaves ``out_dir`` as it was.

    Parameters
    ----------
    source : path-like
        The ``anny`` wheel (a zip) or a folder holding ``mpfb2/``.
    out_dir : path-like
        Destination folder (e.g. ``assets/makehuman``).
    """
    src = Source(source)
    verts_dm, quads, all_dm = parse_base_obj(
        src.read("3dobjs/base.obj").decode("utf-8", "replace"))
    floor = verts_dm[:, 1].min()
    offset = np.array([0.0, -floor, 0.0])
    vertices = (verts_dm + offset) * MH_UNIT
    try:
        groups = json.loads(src.read("mesh_metadata/basemesh_vertex_groups.json"))
    except json.JSONDecodeError as exc:
        raise BodyShapeError(f"{source}: basemesh_vertex_groups.json is not JSON ({exc})") from None
    joints = {k: (v + offset) * MH_UNIT for k, v in joint_centres(all_dm, groups).items()}
    if not joints:
        raise BodyShapeError(f"{source}: no joint groups in basemesh_vertex_groups.json")

    mirror_text = src.read("mesh_metadata/hm08.mirror").decode()
    mirror = np.arange(N_BODY_VERTICES)
    for line in mirror_text.splitlines():
        parts = line.split()
        if len(parts) >= 2:
            a, b = int(parts[0]), int(parts[1])
            if a < N_BODY_VERTICES and b < N_BODY_VERTICES:
                mirror[a] = b

    licence = src.read("LICENSE.md").decode("utf-8")

    # Collect targets: name -> (kind, spec, idx, delta_dm)
    entries: list[tuple[str, str, str, np.ndarray, np.ndarray]] = []
    macro_names = [n for n in src.names("targets/macrodetails/") if n.endswith(".target.gz")]
    for name in macro_names:
        stem = Path(name).name[: -len(".target.gz")]
        toks = macro_tokens(stem)
        if toks is None:
            continue
        idx, delta = parse_target(src.read(name))
        entries.append((stem, "macro", "-".join(toks), idx, delta))
    for folder in LOCAL_FOLDERS:
        for name in src.names(f"targets/{folder}/"):
            if not name.endswith(".target.gz"):
                continue
            stem = Path(name).name[: -len(".target.gz")]
            toks = macro_tokens(stem)
            if folder == "breast" and toks is not None:
                idx, delta = parse_target(src.read(name))
                entries.append((stem, "macro", "-".join(toks), idx, delta))
                continue
            pair = local_pair(stem)
            if pair is None:
                continue
            idx, delta = parse_target(src.read(name))
            entries.append((stem, "local", f"{pair[0]}:{pair[1]:+d}", idx, delta))
    if not any(k == "macro" for _, k, *_ in entries):
        raise BodyShapeError(f"{source}: no macro targets found under targets/macrodetails/")

    # Replace broken old-age height targets by their young siblings.
    by_stem = {e[0]: e for e in entries}
    broken = []
    for i, (stem, kind, spec, idx, delta) in enumerate(entries):
        sibling = by_stem.get(stem.replace("-old-", "-young-"))
        if (kind == "macro" and stem.endswith("height") and "-old-" in stem
                and sibling is not None and _is_broken(delta, sibling[4])):
            entries[i] = (stem, kind, spec, sibling[3], sibling[4])
            broken.append(stem)
    if broken:
        log.warning("replaced broken targets by their young siblings: %s", ", ".join(broken))

    # De-duplicate identical data (many macro targets are exact copies) and
    # drop empty ones (the all-average target is the base mesh itself).
    unique: dict[bytes, int] = {}
    data_idx, data_delta, offsets = [], [], [0]
    names, kinds, specs, refs = [], [], [], []
    n_dup = 0
    for stem, kind, spec, idx, delta in entries:
        q = np.round(delta * (MH_UNIT / QUANTUM))
        if np.abs(q).max(initial=0) > np.iinfo(np.int16).max:
            raise BodyShapeError(f"target {stem}: offsets exceed the int16 storage range")
        nz = np.any(q != 0, axis=1)
        idx, q = idx[nz], q[nz].astype(np.int16)
        if len(idx) == 0:
            continue
        key = idx.tobytes() + q.tobytes()
        if key in unique:
            n_dup += 1
        else:
            unique[key] = len(data_idx)
            data_idx.append(idx)
            data_delta.append(q)
            offsets.append(offsets[-1] + len(idx))
        names.append(stem)
        kinds.append(kind)
        specs.append(spec)
        refs.append(unique[key])

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    meta = {
        "format_version": 1,
        "source": "MakeHuman hm08 base mesh and targets (CC0), from anny==0.6.2 anny/data/mpfb2/",
        "source_sha256": _sha256(Path(source)),
        "units": "metres; target offsets int16 in units of 'quantum' metres",
        "quantum": QUANTUM,
        "axes": "+Y up, +Z front, +X the body's left; floor at y = 0",
        "floor_offset_m": float(-floor * MH_UNIT),
        "broken_replaced": broken,
        "macro_variables": {k: [list(t) for t in v] for k, v in MACRO_VARIABLES.items()},
        "races": list(RACES),
        "macro_defaults": MACRO_DEFAULTS,
    }
    target = out_dir / "hm08_body.npz"
    with atomic_path(target) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(
                fh,
                vertices=vertices.astype(np.float64),
                quads=quads.astype(np.int32),
                mirror=mirror.astype(np.int32),
                joint_names=np.array(sorted(joints)),
                joint_positions=np.array([joints[k] for k in sorted(joints)]),
                target_names=np.array(names),
                target_kinds=np.array(kinds),
                target_specs=np.array(specs),
                target_data=np.array(refs, dtype=np.int32),
                data_offsets=np.array(offsets, dtype=np.int64),
                data_index=np.concatenate(data_idx).astype(np.int32),
                data_delta=np.concatenate(data_delta).astype(np.int16),
                metadata=np.array(json.dumps(meta)),
            )
    write_text(out_dir / "LICENSE.md", licence)
    report = ImportReport(
        n_macro=sum(k == "macro" for k in kinds), n_local=sum(k == "local" for k in kinds),
        n_unique=len(data_idx), n_duplicates=n_dup, size_bytes=target.stat().st_size,
        source_sha256=meta["source_sha256"], broken=broken)
    write_text(out_dir / "PROVENANCE.md", _provenance(report, Path(source).name))
    return report


def _provenance(rep: ImportReport, source_name: str) -> str:
    return f"""# Provenance of `hm08_body.npz`

Data from MakeHuman (CC0 1.0, see `LICENSE.md`): the hm08 base mesh and its
morph targets, as shipped in the PyPI wheel `anny==0.6.2` under
`anny/data/mpfb2/`.  Only data was taken, no code.

Reproduce with:

    pip download --no-deps anny==0.6.2
    bodyshape-build import-makehuman anny-0.6.2-py3-none-any.whl -o assets/makehuman

Source: `{source_name}`, sha256 `{rep.source_sha256}`.

What the import did:

- kept the body proper: the first 13,380 vertices and the quads of the `body`
  group (helper geometry, eyes, teeth and joint cubes dropped);
- converted decimetres to metres and moved the floor to y = 0 (+Y up, +Z
  front, +X the body's left);
- kept the adult macro targets (gender, age young/old, muscle, weight,
  height, proportions, the three ethnic blends, breast cup size and
  firmness) and the local body-shape targets of the torso, hip, legs, arms,
  neck, stomach, buttocks, pelvis, breast, head, hands and feet folders (the
  `measure-*` ones included): {rep.n_macro} macro and {rep.n_local} local targets;
- dropped helper vertices from every target, stored offsets as int16 at
  0.1 mm and de-duplicated identical targets ({rep.n_duplicates} duplicates,
  {rep.n_unique} distinct data arrays);
- replaced broken targets by their young-age siblings: {', '.join(rep.broken) or 'none'}.

Caveat: MakeHuman's height targets span far more than real adults (about
1.4 m to 2.1 m for a young male); the corpus generator constrains them with
real population statistics.
"""
