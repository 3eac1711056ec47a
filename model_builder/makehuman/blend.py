"""MakeHumanBody: the imported hm08 body, blended from its targets like MakeHuman does."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from bodyshape_app.core.assets_path import asset_path
from bodyshape_app.core.errors import BodyShapeError
from model_builder.makehuman.tokens import MACRO_DEFAULTS, TOKEN_VARIABLE, token_weight


def default_asset_path() -> Path:
    """``assets/makehuman/hm08_body.npz`` beside the packages."""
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
        #: The data array of each named target, shape (n_targets,).
        self.target_data = np.asarray(ref, dtype=np.int64)
        # Target indices in the order of _macro / of _local's sides, so the
        # same weights can be given per named target (target_weights).
        self._macro_target: list[int] = []
        self._local_target: dict[str, dict[int, int]] = {}
        for t, (nm, kind, spec, r) in enumerate(zip(self.target_names, kinds, specs, ref)):
            if kind == "macro":
                self._macro.append((tuple(str(spec).split("-")), int(r)))
                self._macro_target.append(t)
            else:
                mod, side = str(spec).rsplit(":", 1)
                self._local.setdefault(mod, {})[int(side)] = int(r)
                self._local_target.setdefault(mod, {})[int(side)] = t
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
        return np.bincount(self.target_data, self.target_weights(macro, local),
                           minlength=self._data.shape[0])

    def target_weights(self, macro: dict[str, float] | None = None,
                       local: dict[str, float] | None = None) -> np.ndarray:
        """Weight of each named target (:attr:`target_names`), shape (n_targets,).

        The rig import blends helper geometry (joint cubes) that the body's
        de-duplicated data arrays leave out, target by target.
        """
        values = self._full_macro(macro)
        table = self._token_table(values)
        w = np.zeros(len(self.target_names))
        for (toks, _), t in zip(self._macro, self._macro_target):
            p = 1.0
            for tok in toks:
                p *= table[tok][0]
            w[t] += p
        for mod, v in (local or {}).items():
            sides = self._local_target.get(mod)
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
