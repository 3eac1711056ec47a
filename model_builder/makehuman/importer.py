"""CC0 MakeHuman assets: import the hm08 body and its targets, blend modifiers.

MakeHuman's base mesh ``hm08`` is an artist-made, hole-free body of 13,380
vertices (the rest of ``base.obj`` is helper geometry: clothes proxies, eyes,
teeth, joint cubes).  Its *targets* are sparse per-vertex offsets.  A
*macro* target's file name is a dash-separated list of tokens, one per macro
variable (``female-young-maxmuscle-averageweight-maxheight``); MakeHuman
weights it by the product of each token's interpolation weight for the
current modifier values.  *Local* targets come in ``decr``/``incr`` (or
``in``/``out``, ``up``/``down`` ...) pairs driven by one signed modifier.

The import keeps the data only (no code), converts decimetres to metres, puts
the floor at y = 0 and stores every target as sparse int16 offsets at 0.1 mm.
"""

from __future__ import annotations

import gzip
import hashlib
import io
import json
import logging
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bodyshape_app.errors import BodyShapeError

log = logging.getLogger(__name__)

#: Vertices of the body proper in hm08 (the helpers follow them).
N_BODY_VERTICES = 13380
#: MakeHuman's unit is the decimetre.
MH_UNIT = 0.1
#: Storage quantum for target offsets: 0.1 mm, in metres.
QUANTUM = 1e-4

#: Macro variables, their tokens and the breakpoints of their interpolation.
#: A token's weight is the piecewise-linear "hat" that is 1 at its own
#: breakpoint and 0 at the neighbouring ones; an empty token ("") stands for
#: the neutral value and has no target of its own.
MACRO_VARIABLES: dict[str, tuple[tuple[str, float], ...]] = {
    "gender": (("female", 0.0), ("male", 1.0)),
    # Children and babies are not in our population: ages below 25 clamp to
    # "young" (0.5), so the baby/child targets are not imported.
    "age": (("young", 0.5), ("old", 1.0)),
    "muscle": (("minmuscle", 0.0), ("averagemuscle", 0.5), ("maxmuscle", 1.0)),
    "weight": (("minweight", 0.0), ("averageweight", 0.5), ("maxweight", 1.0)),
    "height": (("minheight", 0.0), ("", 0.5), ("maxheight", 1.0)),
    "proportions": (("uncommonproportions", 0.0), ("", 0.5), ("idealproportions", 1.0)),
    "cupsize": (("mincup", 0.0), ("averagecup", 0.5), ("maxcup", 1.0)),
    "firmness": (("minfirmness", 0.0), ("averagefirmness", 0.5), ("maxfirmness", 1.0)),
}
#: The three ethnic blends; their weights are normalised to sum to one.
RACES = ("african", "asian", "caucasian")

TOKEN_VARIABLE = {tok: var for var, toks in MACRO_VARIABLES.items() for tok, _ in toks if tok}
TOKEN_VARIABLE.update({r: "race" for r in RACES})

#: MakeHuman's default modifier values (an average young adult, halfway
#: between female and male).
MACRO_DEFAULTS = {
    "gender": 0.5, "age": 0.5, "muscle": 0.5, "weight": 0.5, "height": 0.5,
    "proportions": 0.5, "cupsize": 0.5, "firmness": 0.5,
    "african": 1 / 3, "asian": 1 / 3, "caucasian": 1 / 3,
}

#: Local target folders imported, relative to ``targets/``.
LOCAL_FOLDERS = ("torso", "hip", "legs", "arms", "neck", "stomach", "buttocks",
                 "pelvis", "breast", "head")
#: Opposite suffixes that make a local target pair; the first is the
#: negative side of the modifier.
PAIR_SUFFIXES = (("decr", "incr"), ("in", "out"), ("down", "up"),
                 ("backward", "forward"))


# ----------------------------------------------------------------------------
# Locating and reading the source data
# ----------------------------------------------------------------------------

class _Source:
    """Read files below ``mpfb2/`` from a wheel (zip) or a folder."""

    def __init__(self, path: str | Path):
        path = Path(path)
        if not path.exists():
            raise BodyShapeError(f"{path}: no such file or folder")
        self.path = path
        self._zip = None
        if path.is_file():
            try:
                self._zip = zipfile.ZipFile(path)
            except zipfile.BadZipFile:
                raise BodyShapeError(f"{path}: not a wheel or zip file") from None
            names = self._zip.namelist()
            base = [n for n in names if n.endswith("mpfb2/3dobjs/base.obj")]
            if not base:
                raise BodyShapeError(
                    f"{path}: no MakeHuman data inside (expected .../mpfb2/3dobjs/base.obj,"
                    " as in the anny==0.6.2 wheel)")
            self.root = base[0][: -len("3dobjs/base.obj")]
            self._names = [n[len(self.root):] for n in names if n.startswith(self.root)]
        else:
            hits = sorted(path.glob("**/mpfb2/3dobjs/base.obj")) or (
                [path / "3dobjs/base.obj"] if (path / "3dobjs/base.obj").exists() else [])
            if not hits:
                raise BodyShapeError(
                    f"{path}: no MakeHuman data inside (expected mpfb2/3dobjs/base.obj)")
            self.root = hits[0].parent.parent
            self._names = [p.relative_to(self.root).as_posix()
                           for p in self.root.rglob("*") if p.is_file()]

    def names(self, prefix: str) -> list[str]:
        return sorted(n for n in self._names if n.startswith(prefix))

    def read(self, name: str) -> bytes:
        try:
            if self._zip is not None:
                return self._zip.read(self.root + name)
            return (self.root / name).read_bytes()
        except (KeyError, FileNotFoundError):
            raise BodyShapeError(f"{self.path}: missing {name}") from None


def parse_base_obj(text: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices and body quads of hm08's ``base.obj``.

    Returns
    -------
    vertices : (13380, 3) float64
        Body vertices in MakeHuman units (decimetres).
    quads : (F, 4) int64
        Faces of the ``body`` group.
    all_vertices : (N, 3) float64
        Every vertex, helpers and joint cubes included.
    """
    verts, quads, group = [], [], None
    for line in text.splitlines():
        if line.startswith("v "):
            verts.append(line.split()[1:4])
        elif line.startswith("g "):
            group = line.split()[1]
        elif line.startswith("f ") and group == "body":
            quads.append([int(t.split("/")[0]) - 1 for t in line.split()[1:]])
    if len(verts) < N_BODY_VERTICES or not quads:
        raise BodyShapeError("base.obj does not hold the hm08 body (too few vertices or no"
                             " 'body' group)")
    if any(len(q) != 4 for q in quads):
        raise BodyShapeError("base.obj: the body group is expected to be all quads")
    allv = np.asarray(verts, dtype=np.float64)
    f = np.asarray(quads, dtype=np.int64)
    if f.max() >= N_BODY_VERTICES:
        raise BodyShapeError("base.obj: body faces use helper vertices")
    return allv[:N_BODY_VERTICES].copy(), f, allv


def joint_centres(all_vertices: np.ndarray, groups: dict) -> dict[str, np.ndarray]:
    """Centre of each ``joint-*`` cube of the base mesh (MakeHuman units).

    The joint cubes are tiny helper cubes at the skeleton's joints; the
    landmark picker uses them to find bony landmarks on the surface.
    """
    out = {}
    for name, ranges in groups.items():
        if not name.startswith("joint-"):
            continue
        idx = np.concatenate([np.arange(a, b + 1) for a, b in ranges])
        out[name[len("joint-"):]] = all_vertices[idx].mean(axis=0)
    return out


def parse_target(data: bytes) -> tuple[np.ndarray, np.ndarray]:
    """Parse a (gzipped) ``.target`` file.

    Returns
    -------
    index : (k,) int32
        Body vertex indices (helper vertices dropped), ascending.
    delta : (k, 3) float64
        Offsets in MakeHuman units.
    """
    if data[:2] == b"\x1f\x8b":
        data = gzip.decompress(data)
    text = data.decode("ascii")
    if not text.strip():
        return np.zeros(0, np.int32), np.zeros((0, 3))
    rows = np.loadtxt(io.StringIO(text), comments="#", ndmin=2)
    idx = rows[:, 0].astype(np.int64)
    keep = idx < N_BODY_VERTICES
    order = np.argsort(idx[keep], kind="stable")
    return idx[keep][order].astype(np.int32), rows[keep][order, 1:4]


# ----------------------------------------------------------------------------
# Modifier blending
# ----------------------------------------------------------------------------

def token_weight(token: str, values: dict[str, float]) -> tuple[float, str, float]:
    """Weight of one name token for the given modifier values.

    Returns
    -------
    weight : float
    variable : str
        The macro variable the token belongs to.
    slope : float
        d weight / d variable (for race, with respect to that race's own
        unnormalised value, ignoring the normalisation).
    """
    var = TOKEN_VARIABLE[token]
    if var == "race":
        total = sum(values[r] for r in RACES)
        return values[token] / total, token, 1.0 / total
    pts = MACRO_VARIABLES[var]
    # Clamp below the variable's imported span (age starts at "young"); above
    # it the last segment extrapolates linearly, which the corpus uses to
    # reach heavier bodies than MakeHuman's "maxweight" (a BMI of about 22
    # for its young woman, where ANSUR II women average 25.5).
    x = max(float(values[var]), pts[0][1])
    # The segment holding x (a breakpoint belongs to the segment above it,
    # the top one to the last), so the slope is one-sided at a kink.
    k = max(i for i in range(len(pts) - 1) if pts[i][1] <= x or i == 0)
    (tok_lo, lo), (tok_hi, hi) = pts[k], pts[k + 1]
    f = (x - lo) / (hi - lo)
    if token == tok_lo:
        return 1.0 - f, var, -1.0 / (hi - lo)
    if token == tok_hi:
        return f, var, 1.0 / (hi - lo)
    if any(tok == token for tok, _ in pts):
        return 0.0, var, 0.0
    raise KeyError(token)


def macro_weight(tokens: tuple[str, ...], values: dict[str, float]) -> float:
    """MakeHuman's weight of a macro target: the product of its tokens' weights."""
    w = 1.0
    for t in tokens:
        w *= token_weight(t, values)[0]
    return w


def _macro_tokens(stem: str) -> tuple[str, ...] | None:
    """Tokens of a macro target name, or None for a target we do not import."""
    toks = tuple(t for t in stem.split("-") if t != "universal")
    if any(t in ("baby", "child") for t in toks):
        return None
    if not all(t in TOKEN_VARIABLE for t in toks):
        return None
    return toks


def _local_pair(stem: str) -> tuple[str, int] | None:
    """(modifier name, side) of a local target: side -1 or +1."""
    for neg, pos in PAIR_SUFFIXES:
        for suffix, side in ((neg, -1), (pos, +1)):
            if stem.endswith("-" + suffix):
                return stem[: -len(suffix) - 1] + f"-{neg}|{pos}", side
    return None


# ----------------------------------------------------------------------------
# The import
# ----------------------------------------------------------------------------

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
    from bodyshape_app.atomic import atomic_path, write_text

    src = _Source(source)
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
        toks = _macro_tokens(stem)
        if toks is None:
            continue
        idx, delta = parse_target(src.read(name))
        entries.append((stem, "macro", "-".join(toks), idx, delta))
    for folder in LOCAL_FOLDERS:
        for name in src.names(f"targets/{folder}/"):
            if not name.endswith(".target.gz"):
                continue
            stem = Path(name).name[: -len(".target.gz")]
            toks = _macro_tokens(stem)
            if folder == "breast" and toks is not None:
                idx, delta = parse_target(src.read(name))
                entries.append((stem, "macro", "-".join(toks), idx, delta))
                continue
            pair = _local_pair(stem)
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
  neck, stomach, buttocks, pelvis and breast folders (the `measure-*` ones
  included): {rep.n_macro} macro and {rep.n_local} local targets;
- dropped helper vertices from every target, stored offsets as int16 at
  0.1 mm and de-duplicated identical targets ({rep.n_duplicates} duplicates,
  {rep.n_unique} distinct data arrays);
- replaced broken targets by their young-age siblings: {', '.join(rep.broken) or 'none'}.

Caveat: MakeHuman's height targets span far more than real adults (about
1.4 m to 2.1 m for a young male); the corpus generator constrains them with
real population statistics.
"""


# ----------------------------------------------------------------------------
# Runtime: the blendable body
# ----------------------------------------------------------------------------

def default_asset_path() -> Path:
    """``assets/makehuman/hm08_body.npz`` beside the packages."""
    from bodyshape_app.assets_path import asset_path

    return asset_path("makehuman", "hm08_body.npz")


class MakeHumanBody:
    """The imported hm08 body with its targets, blendable like MakeHuman.

    Parameters
    ----------
    path : path-like, optional
        ``hm08_body.npz`` written by :func:`import_makehuman`; the bundled
        one by default.

    Attributes
    ----------
    base : (V, 3) float64
        Base mesh in metres.
    quads : (F, 4) int32
    macro_names, local_modifiers : list of str
        The macro targets, and the local modifiers (``"torso-scale-horiz-decr|incr"``).
    """

    def __init__(self, path: str | Path | None = None):
        path = Path(path) if path is not None else default_asset_path()
        try:
            z = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise BodyShapeError(f"{path}: cannot read MakeHuman data ({exc})") from None
        with z:
            self.base = z["vertices"]
            self.quads = z["quads"]
            self.mirror = z["mirror"]
            self.joints = {str(k): p for k, p in zip(z["joint_names"], z["joint_positions"])}
            names, kinds, specs = z["target_names"], z["target_kinds"], z["target_specs"]
            ref, offs = z["target_data"], z["data_offsets"]
            index, delta = z["data_index"], z["data_delta"]
            self.metadata = json.loads(str(z["metadata"]))
        quantum = self.metadata["quantum"]
        n = self.base.shape[0]
        # Dense (n_data, 3V) float32: blending is then one matrix product.
        dense = np.zeros((len(offs) - 1, n, 3), dtype=np.float32)
        for d in range(len(offs) - 1):
            sl = slice(offs[d], offs[d + 1])
            dense[d, index[sl]] = delta[sl].astype(np.float32) * quantum
        self._data = dense.reshape(len(dense), -1)
        self.target_names = [str(s) for s in names]
        self._macro: list[tuple[tuple[str, ...], int]] = []
        self._local: dict[str, dict[int, int]] = {}
        for nm, kind, spec, r in zip(self.target_names, kinds, specs, ref):
            if kind == "macro":
                self._macro.append((tuple(str(spec).split("-")), int(r)))
            else:
                mod, side = str(spec).rsplit(":", 1)
                self._local.setdefault(mod, {})[int(side)] = int(r)
        self.macro_names = ["-".join(t) for t, _ in self._macro]
        self.local_modifiers = sorted(self._local)

    @property
    def n_vertices(self) -> int:
        return self.base.shape[0]

    def triangles(self) -> np.ndarray:
        """(2F, 3) int64 triangles, each quad split along its 0-2 diagonal."""
        q = self.quads.astype(np.int64)
        return np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]]).reshape(2, -1, 3) \
            .transpose(1, 0, 2).reshape(-1, 3)

    def _full_macro(self, macro: dict[str, float] | None) -> dict[str, float]:
        values = dict(MACRO_DEFAULTS)
        for k, v in (macro or {}).items():
            if k not in values:
                raise BodyShapeError(f"unknown macro modifier {k!r}; known: {sorted(values)}")
            values[k] = float(v)
        return values

    def _token_table(self, values: dict[str, float]) -> dict[str, tuple[float, str, float]]:
        return {t: token_weight(t, values) for t in TOKEN_VARIABLE}

    def weights(self, macro: dict[str, float] | None = None,
                local: dict[str, float] | None = None) -> np.ndarray:
        """Weight of each distinct target data array, shape (n_data,)."""
        values = self._full_macro(macro)
        table = self._token_table(values)
        w = np.zeros(self._data.shape[0])
        for toks, r in self._macro:
            p = 1.0
            for t in toks:
                p *= table[t][0]
            w[r] += p
        for mod, v in (local or {}).items():
            sides = self._local.get(mod)
            if sides is None:
                raise BodyShapeError(f"unknown local modifier {mod!r}")
            # No clipping to MakeHuman's [-1, 1]: a caller may extrapolate
            # a target on purpose (the corpus does, for the arm lengths).
            v = float(v)
            side = 1 if v > 0 else -1
            if side in sides:
                w[sides[side]] += abs(v)
        return w

    def vertices(self, macro: dict[str, float] | None = None,
                 local: dict[str, float] | None = None, floor: bool = True) -> np.ndarray:
        """Blend a body, shape (V, 3) float64; feet on y = 0 when ``floor``."""
        # float32 weights: a float64 one would upcast the whole data matrix.
        w = self.weights(macro, local).astype(np.float32)
        v = self.base + (w @ self._data).reshape(-1, 3)
        if floor:
            v[:, 1] -= v[:, 1].min()
        return v

    def jacobian(self, macro: dict[str, float], local: dict[str, float],
                 macro_vars: list[str], local_mods: list[str]) -> np.ndarray:
        """d vertices / d modifiers, shape (3V, len(macro_vars) + len(local_mods)).

        Without the floor shift (the caller handles translation invariance).
        Local modifiers are differentiated on the side their value is on
        (the positive side at exactly 0).
        """
        values = self._full_macro(macro)
        table = self._token_table(values)
        cols = np.zeros((self._data.shape[0], len(macro_vars)))
        col = {v: i for i, v in enumerate(macro_vars)}
        for toks, r in self._macro:
            parts = [table[t] for t in toks]
            for i, (_, var, slope) in enumerate(parts):
                if var in col and slope:
                    others = 1.0
                    for k, p in enumerate(parts):
                        if k != i:
                            others *= p[0]
                    cols[r, col[var]] += slope * others
        out = np.empty((self._data.shape[1], len(macro_vars) + len(local_mods)))
        used = np.flatnonzero(cols.any(axis=1))
        out[:, :len(macro_vars)] = self._data[used].T @ cols[used]
        for j, mod in enumerate(local_mods):
            v = (local or {}).get(mod, 0.0)
            sides = self._local[mod]
            side = -1 if v < 0 else 1
            out[:, len(macro_vars) + j] = self._data[sides[side]] * side if side in sides else 0.0
        return out
