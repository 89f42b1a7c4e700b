"""State similarity (paper §4.2): a spatial index over searched states.

Two states are similar when their translations differ by less than delta_t and their
rotations by less than delta_r, the rotation distance being the paper's quaternion geodesic
||ln(q_a^-1 q_b)|| = acos(|q_a . q_b|) (half the relative rotation angle). The index is a hash
grid with cells of edge delta_t over translations, so a query looks at 27 cells and never scans
the history.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np

NEIGHBOUR_OFFSETS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)])


def quat_distance(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Geodesic distance ||ln(qa^-1 qb)|| [rad] of unit quaternions (..., 4), any convention."""
    dot = np.abs(np.sum(np.asarray(qa) * np.asarray(qb), axis=-1))
    return np.arccos(np.clip(dot, 0.0, 1.0))


class StateIndex:
    """Searched states with their owner (the push that produced them)."""

    def __init__(self, translation_threshold: float, rotation_threshold: float, *, rotation: bool):
        self.dt = float(translation_threshold)
        self.dr = float(rotation_threshold)
        self.rotation = rotation
        self._cells: dict[tuple, list[int]] = defaultdict(list)
        self._pos: list[np.ndarray] = []
        self._rot: list[np.ndarray] = []
        self._owner: list[int] = []

    def __len__(self) -> int:
        return len(self._pos)

    def _cell(self, pos: np.ndarray) -> np.ndarray:
        # a joint state (B, 3) is filed under its first body: similar states share its neighbourhood
        return np.floor(np.asarray(pos).reshape(-1, 3)[0] / self.dt).astype(np.int64)

    def add(self, pos: np.ndarray, rot: np.ndarray, owner: int) -> int:
        """Insert a state; returns its index."""
        idx = len(self._pos)
        self._pos.append(np.asarray(pos, float))
        self._rot.append(np.asarray(rot, float))
        self._owner.append(int(owner))
        self._cells[tuple(self._cell(pos))].append(idx)
        return idx

    def owner(self, idx: int) -> int:
        return self._owner[idx]

    def close(self, idx: int, pos: np.ndarray, rot: np.ndarray) -> bool:
        """Whether stored state ``idx`` is similar to (pos, rot): (3,) and (4,), or a joint state of
        several bodies (B, 3) and (B, 4), similar when every body is."""
        if np.any(np.linalg.norm(self._pos[idx] - np.asarray(pos), axis=-1) >= self.dt):
            return False
        return not (self.rotation and np.any(quat_distance(self._rot[idx], rot) >= self.dr))

    def similar(self, pos: np.ndarray, rot: np.ndarray, keep=None) -> bool:
        """Whether a stored state accepted by ``keep(idx)`` (all when None) is similar to (pos, rot)."""
        pos = np.asarray(pos, float)
        base = self._cell(pos)
        for off in NEIGHBOUR_OFFSETS:
            for idx in self._cells.get(tuple(base + off), ()):
                if (keep is None or keep(idx)) and self.close(idx, pos, rot):
                    return True
        return False
