"""The checker's walk along the motion between saved frames (``asmwarp.check``): every surface
point of a pair is followed along its own path, and measured wherever it could have reached its
limit since it was last measured.

A moving part follows the straight line of its pivot and the slerp of its rotation between two
saved frames (``check_geometry.Motion``). Along one interval a point of it travels at most
``|shift| + angle * r`` (r: its distance from the rotation axis), and the distance from a point
to a moving surface changes at most as fast as that surface's fastest point, or as the point
itself moves in the surface's frame. A point measured with clearance c (its limit less its signed
depth) cannot pass its limit before it has travelled c, so it is measured again after
``max(c, motion_step)`` of its own path: no point moves more than ``CheckConfig.motion_step``
between two measurements where it could be past its limit, the check's only allowance beyond the
paper's threshold (``CheckConfig.tolerance``). Each point keeps its own pace, so points near a
screw's axis or far from the other part are measured rarely, and the points due are measured in
one exact query per round. A point outside the other part's bounding box is bounded by its
distance to the box, with no query; and on a closed surface a point keeps the side it was on
while its path since its last measurement is shorter than its two distances from the surface,
so only points that may have crossed it take the inside test (rays).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from asmwarp.check_geometry import ROUND_OFF, ExactChecker, Motion, PairState
from asmwarp.check_report import StepCheck


class CheckDeadline(Exception):
    """A step check ran past the deadline it was given: the step is not judged either way."""


class Track:
    """One moving part's motion over a run of frames, as arrays over its intervals: interval k
    runs from frame k to frame k + 1, and the last entry (index K) is the run's last frame, still.
    """

    def __init__(self, motions: list[Motion], last: np.ndarray, pivot: np.ndarray):
        zero = np.zeros((1, 3))
        self.pivot = pivot
        """(3,) the point on a straight line, assembled coordinates [input units]."""
        self.rot0 = np.array([m.T0[:3, :3] for m in motions] + [last[:3, :3]]).reshape(-1, 3, 3)
        """(K + 1, 3, 3) rotation at each interval's start."""
        self.start = np.concatenate([np.array([m.start for m in motions]).reshape(-1, 3),
                                     (last[:3, :3] @ pivot + last[:3, 3])[None]])
        """(K + 1, 3) the pivot's world position at each interval's start [input units]."""
        self.shift = np.concatenate([np.array([m.shift for m in motions]).reshape(-1, 3), zero])
        """(K + 1, 3) the pivot's displacement over each interval [input units]."""
        self.rotvec = np.concatenate([np.array([m.rotvec for m in motions]).reshape(-1, 3), zero])
        """(K + 1, 3) world rotation vector over each interval [rad]."""
        self.reach = np.array([m.reach for m in motions] + [0.0])
        """(K + 1,) largest distance of the part's surface points from each interval's axis."""
        self.speed = np.linalg.norm(self.shift, axis=1)
        self.angle = np.linalg.norm(self.rotvec, axis=1)
        self.axis = np.divide(self.rotvec, self.angle[:, None], out=np.zeros_like(self.rotvec),
                              where=self.angle[:, None] > 0.0)

    @property
    def intervals(self) -> int:
        return len(self.angle) - 1

    def world(self, k: np.ndarray, s: np.ndarray, local: np.ndarray) -> np.ndarray:
        """(N, 3) world positions at parameter s (N,) of interval k (N,) of the part's points
        ``local`` (N, 3), its assembled coordinates."""
        arm = np.einsum("nij,nj->ni", self.rot0[k], local - self.pivot)
        return Rotation.from_rotvec(s[:, None] * self.rotvec[k]).apply(arm) + self.start[k] + s[:, None] * self.shift[k]

    def local(self, k: np.ndarray, s: np.ndarray, world: np.ndarray) -> np.ndarray:
        """(N, 3) the world points ``world`` in the part's assembled coordinates at (k, s)."""
        v = Rotation.from_rotvec(s[:, None] * self.rotvec[k]).apply(world - self.start[k] - s[:, None] * self.shift[k],
                                                                    inverse=True)
        return np.einsum("nji,nj->ni", self.rot0[k], v) + self.pivot

    def own_rate(self, k: np.ndarray, local: np.ndarray) -> np.ndarray:
        """(N,) path length over interval k of the part's points ``local`` [input units]."""
        arm = np.einsum("nij,nj->ni", self.rot0[k], local - self.pivot)
        return self.speed[k] + self.angle[k] * np.linalg.norm(np.cross(arm, self.axis[k]), axis=1)

    def surface_rate(self, k: np.ndarray, world0: np.ndarray, own: np.ndarray) -> np.ndarray:
        """(N,) bound on how much the distance from points to this part's surface changes over
        interval k [input units]: the surface's fastest point, or the points' own motion in this
        part's frame, for points at ``world0`` (N, 3) at the interval's start that themselves
        travel ``own`` (N,)."""
        axis_distance = np.linalg.norm(np.cross(world0 - self.start[k], self.axis[k]), axis=1)
        return self.speed[k] + self.angle[k] * np.minimum(self.reach[k], axis_distance + self.speed[k] + own)


class Sweep:
    """One direction of a pair along a run: the points of part ``own`` against the surface of
    part ``other``, each point walked at its own pace (see the module docstring)."""

    def __init__(self, checker: ExactChecker, own: str, other: str, limit: np.ndarray,
                 tracks: dict[str, Track], intervals: int):
        self.points = checker.geom(own).points
        self.surface = checker.geom(other)
        self.limit = limit
        self.own, self.other = tracks.get(own), tracks.get(other)
        self.K = intervals
        self.step = checker.motion_step
        n = len(self.points)
        self.k = np.zeros(n, np.int64)
        self.s = np.zeros(n)
        self.clear = np.zeros(n)
        self.rate = self.rates(np.arange(n))
        self.post = np.zeros(n, bool)
        """Points past their limit: from then on measured at frames only, for the report."""
        self.seen = np.zeros(n, bool)
        self.gap = np.zeros(n)
        """Each point's distance from ``other``'s surface at its last measurement, or a lower
        bound of it (its distance from ``other``'s bounding box) [input units]."""
        self.inside = np.zeros(n, bool)
        """Whether each point was inside ``other`` at its last measurement."""
        self.travel = np.zeros(n)
        """Path each point has travelled since it was last measured [input units]."""

    def depth(self, idx: np.ndarray) -> np.ndarray:
        """(n,) signed depth of points ``idx`` in ``other`` at their (k, s), positive inside
        [input units]: exact inside ``other``'s bounding box; outside it, minus the distance to
        the box, a bound that only shortens a clearance. A point of a closed surface keeps the
        side it was on while its path since then is shorter than its two distances from the
        surface (it cannot have crossed it); only the others take the inside test."""
        y = self.place(idx)
        lo, hi = self.surface.bounds
        gap = np.linalg.norm(np.maximum(np.maximum(lo - y, y - hi), 0.0), axis=1)
        inside = np.zeros(len(idx), bool)
        near = np.flatnonzero(gap <= 0.0)
        gap[near] = self.surface.distance(y[near])
        kept = self.seen[idx[near]] & (self.travel[idx[near]] < self.gap[idx[near]] + gap[near]) & self.surface.closed
        inside[near[kept]] = self.inside[idx[near[kept]]]
        test = near[~kept]
        inside[test] = self.surface.inside(y[test])
        self.seen[idx], self.gap[idx], self.inside[idx], self.travel[idx] = True, gap, inside, 0.0
        return np.where(inside, gap, -gap)

    def place(self, idx: np.ndarray) -> np.ndarray:
        """(n, 3) points ``idx`` at their (k, s), in ``other``'s assembled coordinates."""
        w = self.points[idx] if self.own is None else self.own.world(self.k[idx], self.s[idx], self.points[idx])
        return w if self.other is None else self.other.local(self.k[idx], self.s[idx], w)

    def rates(self, idx: np.ndarray) -> np.ndarray:
        """(n,) bound on how much points ``idx``'s depth changes over their interval k."""
        k, p = self.k[idx], self.points[idx]
        own = np.zeros(len(idx)) if self.own is None else self.own.own_rate(k, p)
        if self.other is None:
            return own
        w0 = p if self.own is None else self.own.world(k, np.zeros(len(idx)), p)
        return own + self.other.surface_rate(k, w0, own)

    def advance(self, idx: np.ndarray) -> np.ndarray:
        """Move points ``idx`` (just measured) to where each must be measured next; returns
        those that are still to be measured in this run."""
        jump = self.post[idx]
        path = np.where(jump, np.inf, np.maximum(self.clear[idx], self.step))
        covered = np.where(jump, -np.inf, self.clear[idx])  # path the clearance covers
        moving = np.ones(len(idx), bool)
        keep = np.ones(len(idx), bool)
        while moving.any():
            m = np.flatnonzero(moving)
            i = idx[m]
            left = (1.0 - self.s[i]) * self.rate[i]
            land = (path[m] <= left) & ~jump[m]
            lm, li = m[land], i[land]
            self.s[li] = np.minimum(self.s[li] + path[lm] / np.where(self.rate[li] > 0.0, self.rate[li], 1.0), 1.0)
            self.travel[li] += path[lm]
            moving[lm] = False
            hop, hi = m[~land], i[~land]
            self.travel[hi] += left[~land]
            path[hop] -= left[~land]
            covered[hop] -= left[~land]
            self.k[hi] += 1
            self.s[hi] = 0.0
            end = self.k[hi] >= self.K
            # at the run's last frame: measured there unless the clearance covered the way to it
            done = end & (covered[hop] >= 0.0)
            keep[hop[done]] = False
            moving[hop[end]] = False
            go = hop[~end]
            moving[go] = ~jump[go]
            if len(go):
                self.rate[idx[go]] = self.rates(idx[go])
        return idx[keep & (self.k[idx] <= self.K)]


def walk_pair(checker: ExactChecker, pair: PairState, run: list[dict[str, np.ndarray]],
              motions: dict[str, list[Motion]], pivots: dict[str, np.ndarray], first_frame: int, sc: StepCheck,
              budget: list[int], deadline: float | None = None) -> dict[str, Any] | None:
    """Check one pair along a run of well-formed frames: both directions (a's points in b, b's
    in a), every point walked at its own pace (``Sweep``) from the run's first frame to its last.
    Updates ``sc``'s maxima and counts; returns the pair's first violation (the earliest frame
    and parameter), or None.

    Args:
        run: the frames, part id -> (4, 4) pose of each moving part.
        motions: moving part id -> its motion over each interval of ``run`` (len(run) - 1).
        pivots: moving part id -> the point of it on a straight line (assembled coordinates).
        first_frame: the index of ``run[0]`` among the step's frames.
        budget: [rounds of measurement so far in the step]; updated. Past
            ``CheckConfig.max_poses`` the walk stops (the caller reports the step unchecked).
        deadline: a ``time.perf_counter()`` past which the walk raises ``CheckDeadline``.
    """
    tracks = {p: Track(motions[p], run[-1][p], pivots[p]) for p in (pair.a, pair.b) if p in motions}
    intervals = len(run) - 1
    first = None
    for own, other, limit in ((pair.a, pair.b, pair.limit_ab), (pair.b, pair.a, pair.limit_ba)):
        sweep = Sweep(checker, own, other, limit, tracks, intervals)
        todo = np.arange(len(sweep.points))
        while len(todo):
            if deadline is not None and time.perf_counter() > deadline:
                raise CheckDeadline(f"step not judged by its deadline ({budget[0]} rounds of measurement)")
            if budget[0] > checker.config.max_poses:
                break
            budget[0] += 1
            k, s = sweep.k[todo], sweep.s[todo]
            sd = sweep.depth(todo)
            excess = sd - limit[todo]
            sc.poses_checked += int(np.any(s > 0.0))
            deepest = int(np.argmax(sd))
            if sd[deepest] > sc.max_penetration:
                sc.max_penetration, sc.max_frame = float(sd[deepest]), first_frame + int(k[deepest])
                sc.max_part, sc.max_moving_part = pair.b, pair.a
            over = excess > ROUND_OFF * checker.units
            sc.violations += int(over.sum())
            new = np.flatnonzero(over & ~sweep.post[todo])
            if len(new):
                j = new[np.lexsort((s[new], k[new]))[0]]
                if first is None or (int(k[j]), float(s[j])) < (first["frame"] - first_frame, first["s"]):
                    first = {"frame": first_frame + int(k[j]), "s": float(s[j]), "moving": pair.a, "other": pair.b,
                             "penetration": float(sd[j]), "threshold": pair.threshold, "excess": float(excess[j])}
                sweep.post[todo[new]] = True
            sweep.clear[todo] = -excess
            todo = sweep.advance(todo)
    return first
