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
import zipfile
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from .atomic import atomic_path
from .errors import BodyShapeError
from .template import Template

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
        if not path.is_file():
            hint = " (bundled models: male, female, all)" if not path.suffix else ""
            raise BodyShapeError(f"{path}: no such model file{hint}")
        try:
            with np.load(path, allow_pickle=False) as z:
                files = set(z.files)
                for key in ("format_version", "metadata", *_ARRAYS):
                    if key not in files:
                        raise BodyShapeError(f"{path}: not a BodyShape model: missing '{key}'")
                version = z["format_version"]
                if version.shape != () or version.dtype.kind not in "iu":
                    raise BodyShapeError(f"{path}: format_version must be an integer scalar")
                version = int(version)
                if version > FORMAT_VERSION:
                    raise BodyShapeError(
                        f"{path}: model format {version} is newer than this BodyShape reads "
                        f"(up to {FORMAT_VERSION}); upgrade BodyShape to open it")
                if version < 1:
                    raise BodyShapeError(f"{path}: invalid format_version {version}")
                arrays = {k: np.array(z[k]) for k in _ARRAYS}
                meta_raw = z["metadata"]
        except BodyShapeError:
            raise
        except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as exc:
            raise BodyShapeError(f"{path}: not a readable model file, truncated or damaged "
                                 f"({type(exc).__name__}: {exc})") from None
        try:
            metadata = json.loads(str(meta_raw))
        except json.JSONDecodeError as exc:
            raise BodyShapeError(f"{path}: metadata is not valid JSON ({exc})") from None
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


def _validate(path: Path, arrays: dict, meta: dict) -> None:
    """Raise BodyShapeError naming the first inconsistency of a model file."""
    def bad(msg):
        raise BodyShapeError(f"{path}: {msg}")

    for key, (kinds, ndim) in _ARRAYS.items():
        a = arrays[key]
        if a.dtype.kind not in kinds:
            bad(f"'{key}' has dtype {a.dtype}, expected {'float' if kinds == 'f' else 'integer'}")
        if a.ndim != ndim:
            bad(f"'{key}' has shape {a.shape}, expected {ndim} dimensions")
        if kinds == "f" and not np.isfinite(a).all():
            bad(f"'{key}' contains NaN or infinity")
    d = arrays["mean"].shape[0]
    k = arrays["components"].shape[0]
    if d % 3:
        bad(f"'mean' has {d} entries, not a multiple of 3")
    if arrays["components"].shape[1] != d:
        bad(f"'components' has shape {arrays['components'].shape}, expected ({k}, {d})")
    if arrays["stdev"].shape != (k,):
        bad(f"'stdev' has shape {arrays['stdev'].shape}, expected ({k},)")
    if np.any(arrays["stdev"] <= 0):
        bad("'stdev' must be positive")
    f = arrays["faces"]
    if f.shape[1] != 3 or f.size == 0 or f.min() < 0 or f.max() >= d // 3:
        bad(f"'faces' must be (F, 3) indices below {d // 3}")
    n = arrays["train_weights"].shape[0]
    if arrays["train_weights"].shape != (n, k):
        bad(f"'train_weights' has shape {arrays['train_weights'].shape}, expected (n, {k})")
    if not isinstance(meta, dict):
        bad("metadata must be a JSON object")
    for key in _META_KEYS:
        if key not in meta:
            bad(f"metadata lacks '{key}'")
    attrs = meta["attributes"]
    if not isinstance(attrs, list) or not attrs:
        bad("metadata 'attributes' must be a non-empty list")
    for a in attrs:
        missing = [x for x in _ATTR_KEYS if not isinstance(a, dict) or x not in a]
        if missing:
            bad(f"attribute entry {a.get('name', a) if isinstance(a, dict) else a!r} "
                f"lacks {', '.join(missing)}")
    p = len(attrs)
    if arrays["train_attributes"].shape != (n, p):
        bad(f"'train_attributes' has shape {arrays['train_attributes'].shape}, "
            f"expected ({n}, {p}) for {p} attributes")
    lm = meta["landmarks"]
    if not isinstance(lm, dict) or any(not isinstance(v, int) or not 0 <= v < d // 3
                                       for v in lm.values()):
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
