"""Which measurements of a scanned individual the scan did not see.

A fit fills what the scanner missed (under the arms, between the legs, the
crown, the soles) from the shape model; a measurement resting mostly on
that surface is the model's, not the person's.  The fit finds which
vertices it matched (:mod:`bodyshape_app.fitting`), the individual's file
carries them (:mod:`bodyshape_app.io.seen_file`), and this says which
measurements they leave to the model, for ``bodyshape measure`` and the
window's rows.
"""

from __future__ import annotations

import numpy as np

from ..core.errors import some_names
from .measurer import Measurer, default_measurer

#: A measurement whose sensitivity to the body's vertices lies mostly (more
#: than this share of its gradient's magnitude) on vertices the scan did not
#: see comes mainly from the model, not from the person.  A height is half
#: its landmark and half the sole (unseen, but standing on the floor): not
#: flagged unless its landmark is unseen too.
UNSEEN_SHARE = 0.5


def unseen_measurements(vertices: np.ndarray, seen: np.ndarray,
                        share: float = UNSEEN_SHARE,
                        measurer: Measurer | None = None) -> dict[str, float]:
    """The measurements of a fitted body that rest mainly on surface the scan did not see.

    Each measurement's Jacobian (:meth:`~bodyshape_app.measurement.measurer.
    Measurer.evaluate`) says which vertices it depends on and how much; the
    share of its magnitude on unseen vertices is what the model supplied.

    Parameters
    ----------
    vertices : (V, 3) float
        The fitted body (rest pose, base resolution).
    seen : (V,) bool
        Vertices matched to the scan.
    share : float
        Flag a measurement whose unseen share is over this.
    measurer : Measurer, optional
        The bundled template's by default.

    Returns
    -------
    dict of str to float
        Measurement name -> its unseen share (0-1, 3 decimals), for shares
        over ``share``.
    """
    m = measurer or default_measurer()
    _, jac = m.evaluate(vertices)
    mag = np.linalg.norm(jac, axis=2)                      # (M, V)
    total = mag.sum(axis=1)
    unseen = mag[:, ~np.asarray(seen, bool)].sum(axis=1) / np.where(total > 0, total, 1.0)
    return {n: round(float(u), 3) for n, u in zip(m.names, unseen) if u > share + 1e-9}


def unseen_phrase(share: float) -> str:
    """The flag's words, e.g. "the model's: 62% of it on surface the scan did not see"."""
    return f"the model's: {share:.0%} of it on surface the scan did not see"


def unseen_summary(unseen: dict[str, float], shown: int = 4) -> str:
    """One line for a status bar: how many are the model's, the most unseen by name."""
    names = sorted(unseen, key=unseen.get, reverse=True)
    return (f"{len(unseen)} measurement{'s' if len(unseen) != 1 else ''} come from the model "
            f"more than the scan ({some_names(names, shown)}; marked °)")
