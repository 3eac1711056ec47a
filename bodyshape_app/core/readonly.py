"""Read-only data: arrays and mappings handed out that no caller can change in place.

As trimesh tracks its arrays, the runtime's models, templates, bodies, edit
requests and the window's state hold read-only arrays: a body's
measurements are of its vertices, and a model synthesises from copies made
at load, so a write in place would make them lie without a word.  A write
is a ``ValueError`` instead.
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

import numpy as np


def frozen_array(a, dtype=None) -> np.ndarray | None:
    """A read-only array of ``a``: ``a`` itself when it already is one (no copy),
    else a copy (None stays None)."""
    if a is None:
        return None
    if isinstance(a, np.ndarray) and not a.flags.writeable and (dtype is None
                                                               or a.dtype == dtype):
        return a
    a = np.array(a, dtype=dtype)
    a.flags.writeable = False
    return a


def frozen_mapping(m: Mapping) -> Mapping:
    """A read-only copy of ``m`` (a ``MappingProxyType`` over a new dict)."""
    return MappingProxyType(dict(m))
