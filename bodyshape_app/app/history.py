"""Undo and redo: snapshots of what the user asked for, kept to a depth."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..core.readonly import frozen_array, frozen_mapping

#: Undo steps kept: a long drag session, a few hundred KB of weights.
UNDO_DEPTH = 200


@dataclass(frozen=True)
class Snapshot:
    """What undo restores: the body and what the user asked for (read-only).

    Attributes
    ----------
    weights : (k,) float64
    requested : mapping of str to float
    holds : frozenset of str
    offset : (V, 3) float64 or None
    reference : (k,) float64 or None
    source : str
        Where the body started (undoing an Open individual goes back to
        the body before, and its name).
    unseen : mapping of str to float
        The measurements its scan did not see, if it is a fitted scan.
    """

    weights: np.ndarray
    requested: Mapping[str, float]
    holds: frozenset
    offset: np.ndarray | None
    reference: np.ndarray | None
    source: str = "average"
    unseen: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "weights", frozen_array(self.weights))
        object.__setattr__(self, "offset", frozen_array(self.offset))
        object.__setattr__(self, "reference", frozen_array(self.reference))
        object.__setattr__(self, "requested", frozen_mapping(self.requested))
        object.__setattr__(self, "holds", frozenset(self.holds))
        object.__setattr__(self, "unseen", frozen_mapping(self.unseen))


class History:
    """The undo and redo stacks of :class:`Snapshot` (at most ``depth`` undo steps)."""

    def __init__(self, depth: int = UNDO_DEPTH):
        self.depth = depth
        self._undo: list[Snapshot] = []
        self._redo: list[Snapshot] = []

    def mark(self, now: Snapshot) -> None:
        """An undo point at ``now``; what could be redone is gone."""
        self._undo.append(now)
        self._redo.clear()
        del self._undo[:-self.depth]

    def undo(self, now: Snapshot) -> Snapshot | None:
        """The snapshot to go back to (``now`` becomes redoable), or None."""
        if not self._undo:
            return None
        self._redo.append(now)
        return self._undo.pop()

    def redo(self, now: Snapshot) -> Snapshot | None:
        """The snapshot to go forward to (``now`` becomes undoable), or None."""
        if not self._redo:
            return None
        self._undo.append(now)
        return self._redo.pop()

    def clear(self) -> None:
        self._undo.clear()
        self._redo.clear()

    @property
    def can_undo(self) -> bool:
        return bool(self._undo)

    @property
    def can_redo(self) -> bool:
        return bool(self._redo)
