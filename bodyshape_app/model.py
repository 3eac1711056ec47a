"""The shape model: PCA of bodies plus a linear regression on their attributes.

A body is ``mean + w @ components`` for a weight vector ``w`` (k,).  The
model file keeps the training bodies' weights W (n, k) and attributes A
(n, p), so the regression of the paper, ``M = W A+`` with rows
``a_i = [x_1 ... x_p 1]``, can be taken on any subset of attributes when it is
needed:

- regressing on the requested attributes alone lets the others follow the
  population trend (the paper's Fig. 3a);
- regressing on the requested *and* held attributes, with the held ones at
  their current values, keeps those fixed (Fig. 3b);
- editing an existing body uses the model's linearity: ``w' = w + M (a' - a)``.

The file format (``.npz``, no pickles) is defined here, where it is read;
the builder writes it through :func:`save_model`.
"""

from __future__ import annotations

import json
import math
import os
import re
import zipfile
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
from numpy.lib import format as npformat

from .atomic import atomic_path
from .errors import BodyShapeError
from .readers import is_number, loads_json, open_regular
from .template import Template
from .vocabulary import BY_NAME

#: Version of the layout written by :func:`save_model`; readers accept up to it.
FORMAT_VERSION = 1

#: The bundled models, by name, in ``assets/models/``.
BUNDLED = ("male", "female", "all")

# key -> (dtype kind(s), number of dimensions)
_ARRAYS = {
    "mean": ("f", 1),
    "components": ("f", 2),
    "stdev": ("f", 1),
    "faces": ("iu", 2),
    "train_weights": ("f", 2),
    "train_attributes": ("f", 2),
}
#: Largest model file and largest sum of its members, uncompressed: the
#: bundled models are 7 MB; 100k vertices x 400 components of float32 is 0.5 GB.
MAX_MODEL_BYTES = 1 << 30
MAX_METADATA_BYTES = 64 << 20
MAX_VERTICES = 2_000_000
MAX_COMPONENTS = 10_000
# Deflated float data barely shrinks; a bomb of zeros shrinks ~1000:1.
# Small members (metadata of repeated keys) may compress well and cost little.
_MAX_RATIO = 50
_RATIO_FLOOR = 1 << 20
_COMPRESSIONS = (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED)
# Traditional encryption, strong encryption, masked local headers.
_ENCRYPTED_FLAGS = 0x1 | 0x40 | 0x2000
_META_DEPTH = 16
_KIND_WORDS = {"f": "float", "iu": "integer", "U": "text"}
_ATTR_NAME = re.compile(r"[a-z_][a-z0-9_]*")
#: Units an attribute may have: metres, kilograms, years, dimensionless.
UNITS = ("m", "kg", "year", "1", "")
KINDS = ("length", "breadth", "girth", "mass", "demographic")
# The percentile levels the app reads (sliders, warnings, ranges).
_NEEDED_PERCENTILES = ("1", "5", "50", "95", "99")
_META_KEYS = ("name", "sex", "attributes", "landmarks", "n_subjects", "provenance")
_ATTR_KEYS = ("name", "unit", "kind", "definition", "mean", "std", "min", "max", "percentiles")


@dataclass(frozen=True)
class Attribute:
    """One regression attribute as the model file describes it.

    ``kind`` is ``length``, ``breadth``, ``girth``, ``mass`` (measured on the
    mesh) or ``demographic`` (sex, age: predicted from the shape).
    ``percentiles`` maps "1", "5", ... "99" to the population's values.
    """

    name: str
    unit: str
    kind: str
    definition: str
    mean: float
    std: float
    min: float
    max: float
    percentiles: dict

    @property
    def measured(self) -> bool:
        return self.kind != "demographic"

    def percentile(self, q: int | str) -> float:
        return float(self.percentiles[str(q)])


def resolve_model_path(name_or_path: str | Path | None) -> Path:
    """A bundled model's name (``male``, ``female``, ``all``) or a path -> a path."""
    from .assets_path import asset_path

    if name_or_path is None:
        name_or_path = "all"
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise BodyShapeError(f"a model is named by a string or a path, not "
                             f"{type(name_or_path).__name__} {_short(name_or_path)}")
    if str(name_or_path) in BUNDLED:
        return asset_path("models", f"{name_or_path}.npz")
    return Path(name_or_path)


class ShapeModel:
    """A loaded, validated shape model.

    Use :meth:`load`; the constructor takes already-checked arrays.

    Attributes
    ----------
    mean : (3V,) float64
    components : (k, 3V) float64
        Orthonormal rows.
    stdev : (k,) float64
        Standard deviation of the training weights along each component.
    faces : (F, 3) int64
    train_weights : (n, k) float64
    train_attributes : (n, p) float64
    attributes : list of Attribute
    metadata : dict
    """

    def __init__(self, arrays: dict, metadata: dict, path: Path | None = None):
        self.path = path
        self.metadata = metadata
        self.mean = arrays["mean"].astype(np.float64)
        self.components = arrays["components"].astype(np.float64)
        self.stdev = arrays["stdev"].astype(np.float64)
        self.faces = arrays["faces"].astype(np.int64)
        self.train_weights = arrays["train_weights"].astype(np.float64)
        self.train_attributes = arrays["train_attributes"].astype(np.float64)
        self.attributes = [Attribute(**{k: a[k] for k in _ATTR_KEYS}) for a in metadata["attributes"]]
        self.attribute_names = [a.name for a in self.attributes]
        self._by_name = {a.name: i for i, a in enumerate(self.attributes)}
        self._regressions: dict[tuple[str, ...], np.ndarray] = {}
        # float32 copies for the hot path: synthesis at slider rate.
        self._mean32 = self.mean.astype(np.float32)
        self._comp32 = self.components.astype(np.float32)

    # ------------------------------------------------------------------
    @classmethod
    def load(cls, name_or_path: str | Path | None = None) -> "ShapeModel":
        """Load and validate a model file (or a bundled model by name).

        Raises
        ------
        BodyShapeError
            Naming the first problem: a missing or truncated file, a missing
            key, a wrong dtype or shape, non-finite values, inconsistent
            metadata, or a format version newer than this reader's.
        """
        path = resolve_model_path(name_or_path)
        try:
            exists = path.exists()
        except (OSError, ValueError):  # a NUL byte or an over-long name
            exists = False
        if not exists:
            hint = " (bundled models: male, female, all)" if not path.suffix else ""
            raise BodyShapeError(f"{path}: no such model file{hint}")
        arrays, metadata = _read_model_file(path)
        _validate(path, arrays, metadata)
        return cls(arrays, metadata, path)

    @classmethod
    def from_arrays(cls, *, mean, components, stdev, faces, train_weights, train_attributes,
                    metadata: dict, **_ignored) -> "ShapeModel":
        """A model from in-memory arrays (as :func:`save_model` takes them), validated."""
        arrays = {"mean": np.asarray(mean, np.float64),
                  "components": np.asarray(components, np.float64),
                  "stdev": np.asarray(stdev, np.float64), "faces": np.asarray(faces),
                  "train_weights": np.asarray(train_weights, np.float64),
                  "train_attributes": np.asarray(train_attributes, np.float64)}
        _validate(Path("<memory>"), arrays, metadata)
        return cls(arrays, metadata)

    # ------------------------------------------------------------------
    @property
    def name(self) -> str:
        return str(self.metadata["name"])

    @property
    def n_components(self) -> int:
        return int(self.components.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self.mean.shape[0] // 3)

    @cached_property
    def template(self) -> Template:
        """The model's topology and landmarks, with the mean body as rest shape."""
        lm = {k: int(v) for k, v in self.metadata["landmarks"].items()}
        return Template(self.mean.reshape(-1, 3).copy(), self.faces, lm)

    @cached_property
    def measurer(self):
        from .measure import Measurer

        return Measurer(self.template)

    def attribute(self, name: str) -> Attribute:
        return self.attributes[self._index(name)]

    def _index(self, name: str) -> int:
        try:
            return self._by_name[name]
        except KeyError:
            raise BodyShapeError(
                f"unknown attribute {name!r}; this model has: {', '.join(self.attribute_names)}"
            ) from None

    # ------------------------------------------------------------------
    # Shape space
    def vertices(self, weights: np.ndarray, resolution: str = "base") -> np.ndarray:
        """Body of the weights (k,) -> (V, 3) float64.

        ``resolution="fine"`` returns the Loop-subdivided body (V + E
        vertices, faces :attr:`fine_faces`): the base body times the
        precomputed subdivision matrix, as fast as a fine basis would be at a
        quarter of its memory.
        """
        w = np.asarray(weights, dtype=np.float32)
        v = (self._mean32 + w @ self._comp32).reshape(-1, 3)
        if resolution == "fine":
            return self.fine.apply(v.astype(np.float64))
        if resolution != "base":
            raise BodyShapeError(f"unknown resolution {resolution!r}; use base or fine")
        return v.astype(np.float64)

    @cached_property
    def fine(self):
        """The Loop subdivision operator of this model's topology."""
        from .resolution import fine_operator

        return fine_operator(self.template)

    def project(self, vertices: np.ndarray) -> np.ndarray:
        """Weights (k,) of a body in template topology (least squares).

        The body is first moved so that its feet are on the floor and its
        left-right centre is the model's (bodies are symmetric, so that is
        the midline): a body exported elsewhere projects onto its shape, not
        its position.  Front-back placement is shape (a belly moves the
        centroid), so it is left as it is.
        """
        v = self.template.check_vertices(vertices, "body")
        v = v - self._placement(v)
        return (v.ravel() - self.mean) @ self.components.T

    def _placement(self, v: np.ndarray) -> np.ndarray:
        # Translation that maps the body's floor and centroid onto the model's.
        m = self.mean.reshape(-1, 3)
        return np.array([v[:, 0].mean() - m[:, 0].mean(), v[:, 1].min() - m[:, 1].min(), 0.0])

    def mahalanobis(self, weights: np.ndarray) -> float:
        """Distance of a body from the training population, in standard deviations."""
        return float(np.sqrt(np.sum((np.asarray(weights) / self.stdev) ** 2)))

    def typicality(self, weights: np.ndarray) -> float:
        """Share of the population (0-1) closer to the mean than this body.

        Under the Gaussian shape model the squared Mahalanobis distance is
        chi-square with k degrees of freedom.
        """
        from scipy.stats import chi2

        return float(chi2.cdf(self.mahalanobis(weights) ** 2, df=self.n_components))

    def attribute_typicality(self, values: dict[str, float]) -> float:
        """Share of the training population (0-1) whose attributes are nearer
        the average than these (Mahalanobis distance, chi-square, on the
        attributes given).

        Unlike :meth:`typicality`, which weighs every shape component, this
        judges the *combination of measurements*: a body made by regression
        is smooth in shape space but can still ask for a combination no one
        has (a tall narrow-hipped body with a wide waist).
        """
        from scipy.stats import chi2

        names = [n for n in self.attribute_names if n in values]
        if not names:
            return 0.0
        key = ("__attr_cov__",) + tuple(names)
        if key not in self._regressions:
            A = self.train_attributes[:, [self._index(n) for n in names]]
            cov = np.atleast_2d(np.cov(A, rowvar=False))
            self._regressions[key] = (A.mean(axis=0), np.linalg.pinv(cov))
        mean, prec = self._regressions[key]
        d = np.array([values[n] for n in names]) - mean
        return float(chi2.cdf(float(d @ prec @ d), df=len(names)))

    # ------------------------------------------------------------------
    # Regression
    def regression(self, names: tuple[str, ...] | list[str]) -> np.ndarray:
        """The paper's ``M = W A+`` on a subset of attributes.

        Returns
        -------
        (k, len(names) + 1) float64
            Weights are ``M @ [x_1 ... x_q 1]``.
        """
        key = tuple(names)
        if key not in self._regressions:
            cols = [self._index(n) for n in key]
            A = np.column_stack([self.train_attributes[:, cols], np.ones(len(self.train_weights))])
            # Standardise columns so the least-squares problem is well
            # conditioned whatever the units (kg next to metres).
            scale = np.ones(A.shape[1])
            if cols:
                scale[:-1] = np.maximum(self.train_attributes[:, cols].std(axis=0), 1e-12)
            coef, *_ = np.linalg.lstsq(A / scale, self.train_weights, rcond=None)
            self._regressions[key] = (coef / scale[:, None]).T
        return self._regressions[key]

    def check_values(self, values: dict[str, float]) -> dict[str, float]:
        """Validate requested attribute values; returns them as floats."""
        out = {}
        for name, value in values.items():
            attr = self.attribute(name)
            try:
                x = float(value)
            except (TypeError, ValueError):
                raise BodyShapeError(f"{name}: not a number: {value!r}") from None
            if not math.isfinite(x):
                raise BodyShapeError(f"{name}: value must be finite, got {value!r}")
            if attr.unit in ("m", "kg") and x <= 0:
                raise BodyShapeError(f"{name}: must be positive, got {x} {attr.unit}")
            out[name] = x
        return out

    def predict_weights(self, values: dict[str, float], others: str = "trend") -> np.ndarray:
        """Weights (k,) of the body with the given attribute values.

        Parameters
        ----------
        values : dict
            Attribute name -> value (SI units).
        others : {"trend", "mean"}
            Attributes not given follow the population trend (regression on
            the given ones alone, Fig. 3a) or sit at the population mean
            (regression on all attributes, Fig. 3b).
        """
        values = self.check_values(values)
        if others == "trend":
            names = [n for n in self.attribute_names if n in values]
            x = [values[n] for n in names]
        elif others == "mean":
            names = list(self.attribute_names)
            x = [values.get(n, a.mean) for n, a in zip(names, self.attributes)]
        else:
            raise ValueError(f"others must be 'trend' or 'mean', not {others!r}")
        return self.regression(names) @ np.append(x, 1.0)

    def edit(self, weights: np.ndarray, changes: dict[str, float],
             current: dict[str, float], hold: list[str] | tuple[str, ...] = ()) -> np.ndarray:
        """Edit a body's attributes by the model's linearity: ``w + M (a' - a)``.

        Parameters
        ----------
        weights : (k,) float
            The body being edited (the mean, a synthesized or a projected one).
        changes : dict
            Attribute -> new value.
        current : dict
            Attribute -> the body's current value (e.g. measured on its mesh).
        hold : sequence of str
            Attributes kept at their current values; the others not changed
            follow the population trend.
        """
        changes = self.check_values(changes)
        hold = [h for h in hold if h not in changes]
        for h in hold:
            self._index(h)
        names = [n for n in self.attribute_names if n in changes or n in hold]
        missing = [n for n in names if n not in current]
        if missing:
            raise BodyShapeError(f"current value unknown for {', '.join(missing)}")
        delta = np.array([changes[n] - current[n] if n in changes else 0.0 for n in names])
        M = self.regression(names)
        return np.asarray(weights, float) + M[:, :-1] @ delta

    def predict_attributes(self, weights: np.ndarray) -> dict[str, float]:
        """Attributes predicted from the shape (the inverse regression A ~ W).

        For demographic attributes (sex, age) that no tape can measure.
        """
        key = ("__inverse__",)
        if key not in self._regressions:
            Wa = np.column_stack([self.train_weights, np.ones(len(self.train_weights))])
            coef, *_ = np.linalg.lstsq(Wa, self.train_attributes, rcond=None)
            self._regressions[key] = coef
        vals = np.append(np.asarray(weights, float), 1.0) @ self._regressions[key]
        return dict(zip(self.attribute_names, vals.tolist()))

    def attributes_of(self, weights: np.ndarray, vertices: np.ndarray | None = None
                      ) -> dict[str, float]:
        """Every attribute of a body: measured on its mesh where measurable."""
        v = self.vertices(weights) if vertices is None else vertices
        measured = self.measurer(v)
        predicted = None
        out = {}
        for a in self.attributes:
            if a.name in measured:
                out[a.name] = measured[a.name]
            else:
                predicted = predicted or self.predict_attributes(weights)
                out[a.name] = predicted[a.name]
        return out


# ----------------------------------------------------------------------
# Reading the file.  Nothing is handed to numpy's own npz reader: the zip
# structure, each member's .npy header and the metadata are checked first, so
# a damaged or hostile file costs at most about its declared sizes, which are
# capped and tied to the shapes the metadata implies.

def _read_model_file(path: Path) -> tuple[dict, dict]:
    """The arrays and metadata of a model file, structurally checked."""
    def bad(msg):
        raise BodyShapeError(f"{path}: {msg}")

    with open_regular(path, MAX_MODEL_BYTES, "model file") as fh:
        file_size = os.fstat(fh.fileno()).st_size
        try:
            zf = zipfile.ZipFile(fh)
        except Exception as exc:  # zipfile raises many types on damaged input
            bad(f"not a readable model file, truncated or damaged ({_why(exc)})")
        with zf:
            try:
                members = _members(path, zf, file_size)
                for key in ("format_version", "metadata", *_ARRAYS):
                    if key not in members:
                        bad(f"not a BodyShape model: missing '{key}'")
                version = _read_member(path, zf, members["format_version"], "iu", ())
                version = int(version)
                if version > FORMAT_VERSION:
                    bad(f"model format {version} is newer than this BodyShape reads "
                        f"(up to {FORMAT_VERSION}); upgrade BodyShape to open it")
                if version < 1:
                    bad(f"invalid format_version {version}")
                meta_raw = _read_member(path, zf, members["metadata"], "U", ())
                metadata = loads_json(str(meta_raw[()]), str(path), "model metadata",
                                      max_depth=_META_DEPTH)
                _check_metadata(path, metadata)
                # Headers first: every shape is checked against the others
                # before any array data is read.
                headers = {k: _header(path, zf, members[k]) for k in _ARRAYS}
                _check_shapes(path, {k: h[:2] for k, h in headers.items()},
                              len(metadata["attributes"]))
                arrays = {k: _read_member(path, zf, members[k], None, None, headers[k])
                          for k in _ARRAYS}
            except BodyShapeError:
                raise
            except Exception as exc:
                bad(f"not a readable model file, truncated or damaged ({_why(exc)})")
    return arrays, metadata


def _why(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {str(exc)[:120]}"


def _short(x, n: int = 40) -> str:
    """``repr(x)``, cut to about ``n`` characters (a hostile value may be huge)."""
    s = repr(x)
    return s if len(s) <= n else s[:n] + "..."


def _members(path: Path, zf: zipfile.ZipFile, file_size: int) -> dict:
    """``key -> ZipInfo`` of the archive's ``<key>.npy`` members, each checked."""
    out = {}
    total = 0
    for info in zf.infolist():
        name = info.filename
        if info.flag_bits & _ENCRYPTED_FLAGS:
            raise BodyShapeError(f"{path}: member {name!r} is encrypted; model files are not")
        if info.compress_type not in _COMPRESSIONS:
            raise BodyShapeError(f"{path}: member {name!r} uses zip compression method "
                                 f"{info.compress_type}; model files are stored or deflated")
        if info.header_offset + info.compress_size > file_size:
            raise BodyShapeError(f"{path}: member {name!r} runs past the end of the file "
                                 "(truncated or damaged)")
        if info.compress_type == zipfile.ZIP_STORED and info.file_size != info.compress_size:
            raise BodyShapeError(f"{path}: member {name!r} has inconsistent sizes (damaged)")
        if (info.file_size > _RATIO_FLOOR
                and info.file_size > _MAX_RATIO * max(info.compress_size, 1)):
            raise BodyShapeError(
                f"{path}: member {name!r} would expand {info.compress_size} bytes to "
                f"{info.file_size}; refusing a likely zip bomb")
        total += info.file_size
        if total > MAX_MODEL_BYTES:
            raise BodyShapeError(f"{path}: the archive's members add up to more than "
                                 f"{MAX_MODEL_BYTES >> 20} MiB")
        key = name[:-4] if name.endswith(".npy") else name
        if key in out:
            raise BodyShapeError(f"{path}: member {name!r} appears twice")
        out[key] = info
    return out


def _header(path: Path, zf: zipfile.ZipFile, info: zipfile.ZipInfo):
    """``(dtype, shape, fortran_order, header_length)`` of a ``.npy`` member."""
    key = info.filename[:-4]
    with zf.open(info) as fp:
        try:
            major, minor = npformat.read_magic(fp)
            if (major, minor) == (1, 0):
                shape, fortran, dtype = npformat.read_array_header_1_0(fp)
            elif (major, minor) == (2, 0):
                shape, fortran, dtype = npformat.read_array_header_2_0(fp)
            else:
                raise ValueError(f"unsupported .npy version {major}.{minor}")
        except Exception as exc:  # TokenError, SyntaxError, ValueError, ...
            raise BodyShapeError(f"{path}: '{key}' is not a readable array "
                                 f"({_why(exc)})") from None
        header_len = fp.tell()
    if dtype.hasobject or dtype.fields is not None or dtype.subdtype is not None:
        raise BodyShapeError(f"{path}: '{key}' has dtype {dtype}; model files hold plain "
                             "numbers and text")
    count = math.prod(shape)
    if header_len + count * dtype.itemsize != info.file_size:
        raise BodyShapeError(f"{path}: '{key}' declares shape {shape} of {dtype} but holds "
                             f"{info.file_size - header_len} bytes (truncated or damaged)")
    return dtype, shape, fortran, header_len


def _read_member(path: Path, zf: zipfile.ZipFile, info: zipfile.ZipInfo, kinds, shape,
                 header=None) -> np.ndarray:
    """The array of a ``.npy`` member whose dtype kind is in ``kinds`` and shape ``shape``."""
    key = info.filename[:-4]
    dtype, got, fortran, header_len = header or _header(path, zf, info)
    if kinds is not None and dtype.kind not in kinds:
        raise BodyShapeError(f"{path}: '{key}' has dtype {dtype}, expected "
                             f"{_KIND_WORDS.get(kinds, kinds)}")
    if shape is not None and got != shape:
        raise BodyShapeError(f"{path}: '{key}' has shape {got}, expected {shape}")
    if key == "metadata" and dtype.itemsize > MAX_METADATA_BYTES:
        raise BodyShapeError(f"{path}: metadata is larger than {MAX_METADATA_BYTES >> 20} MiB")
    nbytes = math.prod(got) * dtype.itemsize
    with zf.open(info) as fp:
        fp.read(header_len)
        data = fp.read(nbytes)
        # Reading on to the end makes zipfile check the member's CRC.
        if len(data) != nbytes or fp.read(1):
            raise BodyShapeError(f"{path}: '{key}' is truncated or damaged")
    a = np.frombuffer(data, dtype=dtype).reshape(got, order="F" if fortran else "C")
    return a


def _check_shapes(path: Path, shapes: dict, p: int) -> None:
    """Each array's dtype kind, dimensions and agreement with the others and the caps.

    ``shapes`` maps each key of ``_ARRAYS`` to ``(dtype, shape)``; ``p`` is the
    number of attributes in the metadata.
    """
    def bad(msg):
        raise BodyShapeError(f"{path}: {msg}")

    for key, (kinds, ndim) in _ARRAYS.items():
        dtype, shape = shapes[key]
        if dtype.kind not in kinds or dtype.itemsize > 8:
            bad(f"'{key}' has dtype {dtype}, expected {_KIND_WORDS[kinds]}")
        if len(shape) != ndim:
            bad(f"'{key}' has shape {shape}, expected {ndim} dimensions")
    d = shapes["mean"][1][0]
    k = shapes["components"][1][0]
    if d % 3 or d == 0:
        bad(f"'mean' has {d} entries, not a positive multiple of 3")
    if d // 3 > MAX_VERTICES:
        bad(f"'mean' has {d // 3} vertices; this BodyShape reads up to {MAX_VERTICES}")
    if not 1 <= k <= MAX_COMPONENTS:
        bad(f"'components' has {k} rows; expected 1 to {MAX_COMPONENTS} components")
    if shapes["components"][1][1] != d:
        bad(f"'components' has shape {shapes['components'][1]}, expected ({k}, {d})")
    if shapes["stdev"][1] != (k,):
        bad(f"'stdev' has shape {shapes['stdev'][1]}, expected ({k},)")
    f = shapes["faces"][1]
    if f[1] != 3 or f[0] == 0:
        bad(f"'faces' has shape {f}; expected (F, 3) indices below {d // 3}")
    n = shapes["train_weights"][1][0]
    if n < 1 or shapes["train_weights"][1] != (n, k):
        bad(f"'train_weights' has shape {shapes['train_weights'][1]}, expected (n, {k})")
    if shapes["train_attributes"][1] != (n, p):
        bad(f"'train_attributes' has shape {shapes['train_attributes'][1]}, "
            f"expected ({n}, {p}) for {p} attributes")


def _check_metadata(path: Path, meta) -> None:
    """Every metadata field's type and range (what :func:`save_model` writes)."""
    def bad(msg):
        raise BodyShapeError(f"{path}: {msg}")

    if not isinstance(meta, dict):
        bad("metadata must be a JSON object")
    for key in _META_KEYS:
        if key not in meta:
            bad(f"metadata lacks '{key}'")
    for key in ("name", "sex"):
        if not isinstance(meta[key], str) or not meta[key]:
            bad(f"metadata '{key}' must be a non-empty string")
    n = meta["n_subjects"]
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        bad("metadata 'n_subjects' must be a positive integer")
    attrs = meta["attributes"]
    if not isinstance(attrs, list) or not attrs:
        bad("metadata 'attributes' must be a non-empty list")
    seen = set()
    for i, a in enumerate(attrs):
        _check_attribute(bad, i, a)
        if a["name"] in seen:
            bad(f"attribute {a['name']!r} is listed twice")
        seen.add(a["name"])
    lm = meta["landmarks"]
    if not isinstance(lm, dict) or any(not isinstance(v, int) or isinstance(v, bool) or v < 0
                                       for v in lm.values()):
        bad("metadata 'landmarks' must map names to vertex indices")
    prov = meta["provenance"]
    if not isinstance(prov, dict) or any(
            not (v is None or isinstance(v, str) or is_number(v)) for v in prov.values()):
        bad("metadata 'provenance' must be an object of strings (corpus, builder, date, ...)")
    if "n_components" in meta and (not isinstance(meta["n_components"], int)
                                   or isinstance(meta["n_components"], bool)):
        bad("metadata 'n_components' must be an integer")
    ev = meta.get("explained_variance_ratio", [])
    # The last ratios of a rank-deficient PCA are zero give or take rounding.
    if not isinstance(ev, list) or any(not is_number(x) or not -1e-9 <= x <= 1 + 1e-9
                                       for x in ev):
        bad("metadata 'explained_variance_ratio' must be a list of fractions")
    ids = meta.get("subject_ids", [])
    if not isinstance(ids, list) or any(not isinstance(x, str) for x in ids):
        bad("metadata 'subject_ids' must be a list of strings")
    for key in ("units", "description"):
        if key in meta and not isinstance(meta[key], str):
            bad(f"metadata '{key}' must be a string")


def _check_attribute(bad, i: int, a) -> None:
    """One entry of the metadata's ``attributes`` list."""
    if not isinstance(a, dict):
        bad(f"attribute entry {i + 1} must be an object, not {_short(a)}")
    missing = [x for x in _ATTR_KEYS if x not in a]
    name = a.get("name", f"entry {i + 1}")
    if missing:
        bad(f"attribute {_short(name)} lacks {', '.join(missing)}")
    if not isinstance(name, str) or not _ATTR_NAME.fullmatch(name):
        bad(f"attribute entry {i + 1}: name {_short(name)} is not a snake_case identifier")
    unit, kind = a["unit"], a["kind"]
    if not isinstance(unit, str) or unit not in UNITS:
        bad(f"attribute {name!r}: unknown unit {_short(unit)}; "
            f"known: {', '.join(repr(u) for u in UNITS)}")
    if kind not in KINDS:
        bad(f"attribute {name!r}: unknown kind {_short(kind)}; known: {', '.join(KINDS)}")
    if kind != "demographic":
        info = BY_NAME.get(name)
        if info is None:
            bad(f"attribute {name!r} is of kind {kind!r} but is not a measurement BodyShape "
                "knows; other attributes are 'demographic'")
        if (info.unit, info.kind) != (unit, kind):
            bad(f"attribute {name!r} must be a {info.kind} in {info.unit}, not a {kind} "
                f"in {unit}")
    if not isinstance(a["definition"], str):
        bad(f"attribute {name!r}: definition must be a string")
    for key in ("mean", "std", "min", "max"):
        if not is_number(a[key]):
            bad(f"attribute {name!r}: {key} must be a finite number, not {_short(a[key])}")
    if a["std"] < 0 or not a["min"] <= a["max"]:
        bad(f"attribute {name!r}: std must be >= 0 and min <= max")
    pct = a["percentiles"]
    if not isinstance(pct, dict) or any(q not in pct for q in _NEEDED_PERCENTILES):
        bad(f"attribute {name!r}: percentiles must map at least "
            f"{', '.join(_NEEDED_PERCENTILES)} to values")
    levels = []
    for q, v in pct.items():
        try:
            level = float(q)
        except ValueError:
            level = math.nan
        if not 0 <= level <= 100 or not is_number(v):
            bad(f"attribute {name!r}: percentile {_short(q)}: {_short(v)} is not a level "
                "0-100 with a finite value")
        levels.append((level, v))
    values = [v for _, v in sorted(levels)]
    if any(b < a_ for a_, b in zip(values, values[1:])):
        bad(f"attribute {name!r}: percentiles decrease")
    if "percentiles_source" in a and not isinstance(a["percentiles_source"], str):
        bad(f"attribute {name!r}: percentiles_source must be a string")


def _validate(path: Path, arrays: dict, meta: dict) -> None:
    """Raise BodyShapeError naming the first inconsistency of a model's content."""
    def bad(msg):
        raise BodyShapeError(f"{path}: {msg}")

    _check_metadata(path, meta)
    _check_shapes(path, {k: (a.dtype, a.shape) for k, a in arrays.items() if k in _ARRAYS},
                  len(meta["attributes"]))
    for key, (kinds, _) in _ARRAYS.items():
        if kinds == "f" and not np.isfinite(arrays[key]).all():
            bad(f"'{key}' contains NaN or infinity")
    if np.any(arrays["stdev"] <= 0):
        bad("'stdev' must be positive")
    n_vertices = arrays["mean"].shape[0] // 3
    f = arrays["faces"]
    if f.min() < 0 or f.max() >= n_vertices:
        bad(f"'faces' must be (F, 3) indices below {n_vertices}")
    if any(v >= n_vertices for v in meta["landmarks"].values()):
        bad("metadata 'landmarks' must map names to vertex indices")


def save_model(path: str | Path, *, mean, components, stdev, faces, train_weights,
               train_attributes, metadata: dict) -> Path:
    """Write a model file atomically (float32 shape data, float64 attributes)."""
    arrays = {
        "mean": np.asarray(mean, np.float32),
        "components": np.asarray(components, np.float32),
        "stdev": np.asarray(stdev, np.float32),
        "faces": np.asarray(faces, np.int32),
        "train_weights": np.asarray(train_weights, np.float32),
        "train_attributes": np.asarray(train_attributes, np.float64),
    }
    meta = dict(metadata, format_version=FORMAT_VERSION)
    _validate(Path(path), arrays, meta)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, format_version=np.array(FORMAT_VERSION, dtype=np.int64),
                     metadata=np.array(json.dumps(meta, indent=None)), **arrays)
    return Path(path)
