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

import fcl
import numpy as np
import trimesh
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

    def turn(self, k: int, s: np.ndarray) -> Rotation:
        """The rotation at parameters s (N,) of interval k, from the interval's start."""
        return Rotation.from_rotvec(s[:, None] * self.rotvec[k])

    def world(self, k: int, s: np.ndarray, local: np.ndarray) -> np.ndarray:
        """(N, 3) world positions at parameters s (N,) of interval k of the part's points
        ``local`` (N, 3), its assembled coordinates."""
        return self.turn(k, s).apply((local - self.pivot) @ self.rot0[k].T) + self.start[k] + s[:, None] * self.shift[k]

    def local(self, k: int, s: np.ndarray, world: np.ndarray) -> np.ndarray:
        """(N, 3) the world points ``world`` in the part's assembled coordinates at (k, s)."""
        v = self.turn(k, s).apply(world - self.start[k] - s[:, None] * self.shift[k], inverse=True)
        return v @ self.rot0[k] + self.pivot

    def pose(self, k: int, s: float) -> np.ndarray:
        """(4, 4) the part's pose at parameter s of interval k."""
        T = np.eye(4)
        T[:3, :3] = self.turn(k, np.array([s])).as_matrix()[0] @ self.rot0[k]
        T[:3, 3] = self.start[k] + s * self.shift[k] - T[:3, :3] @ self.pivot
        return T

    def own_rate(self, k: int, local: np.ndarray) -> np.ndarray:
        """(N,) path length over interval k of the part's points ``local`` [input units]."""
        arm = (local - self.pivot) @ self.rot0[k].T
        return self.speed[k] + self.angle[k] * np.linalg.norm(np.cross(arm, self.axis[k]), axis=1)

    def surface_rate(self, k: int, world0: np.ndarray, own: np.ndarray) -> np.ndarray:
        """(N,) bound on how much the distance from points to this part's surface changes over
        interval k [input units]: the surface's fastest point, or the points' own motion in this
        part's frame, for points at ``world0`` (N, 3) at the interval's start that themselves
        travel ``own`` (N,)."""
        axis_distance = np.linalg.norm(np.cross(world0 - self.start[k], self.axis[k]), axis=1)
        return self.speed[k] + self.angle[k] * np.minimum(self.reach[k], axis_distance + self.speed[k] + own)


class Sweep:
    """One direction of a pair along a run: the points of part ``own`` against the surface of
    part ``other``. Each point keeps its remaining clearance ``r``: how far it may still travel
    before it could pass its limit (0 or less: it is due for a measurement)."""

    def __init__(self, checker: ExactChecker, own: str, other: str, limit: np.ndarray, tracks: dict[str, Track]):
        self.points = checker.geom(own).points
        self.surface = checker.geom(other)
        self.limit = limit
        self.own, self.other = tracks.get(own), tracks.get(other)
        self.step = checker.motion_step
        n = len(self.points)
        self.k = 0
        self.s = np.zeros(n)
        self.r = np.zeros(n)
        self.rate = np.zeros(n)
        """(N,) bound on each point's path over the current interval [input units] (set where
        the points go at their own pace)."""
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

    def begin(self, k: int) -> None:
        """Start interval k (k = the run's last frame: still) with every point at its start."""
        self.k = k
        self.s[:] = 0.0

    def rates(self, idx: np.ndarray) -> np.ndarray:
        """(n,) bound on how much points ``idx``'s depth changes over the current interval."""
        k, p = self.k, self.points[idx]
        own = np.zeros(len(idx)) if self.own is None else self.own.own_rate(k, p)
        if self.other is None:
            return own
        w0 = p if self.own is None else self.own.world(k, np.zeros(len(idx)), p)
        return own + self.other.surface_rate(k, w0, own)

    def place(self, idx: np.ndarray) -> np.ndarray:
        """(n, 3) points ``idx`` at their s, in ``other``'s assembled coordinates."""
        k, s = self.k, self.s[idx]
        w = self.points[idx] if self.own is None else self.own.world(k, s, self.points[idx])
        return w if self.other is None else self.other.local(k, s, w)

    def depth(self, idx: np.ndarray) -> np.ndarray:
        """(n,) signed depth of points ``idx`` in ``other`` at their s, positive inside [input
        units]: exact inside ``other``'s bounding box; outside it, minus the distance to the box,
        a bound that only shortens a clearance. A point of a closed surface keeps the side it was
        on while its path since then is shorter than its two distances from the surface (it
        cannot have crossed it); only the others take the inside test."""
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

    def move(self, idx: np.ndarray, path: np.ndarray) -> np.ndarray:
        """Move points ``idx`` on by ``path`` (n,) of their own path, at most to the interval's
        end; returns those that stopped short of it (due for a measurement there)."""
        left = (1.0 - self.s[idx]) * self.rate[idx]
        short = path < left
        go = np.minimum(path, left)
        self.s[idx] = np.where(short, self.s[idx] + path / np.where(self.rate[idx] > 0.0, self.rate[idx], 1.0), 1.0)
        self.r[idx] -= go
        self.travel[idx] += go
        return idx[short]


class Walk:
    """The checking of one pair along a run, both directions at once (``walk_pair``)."""

    def __init__(self, checker: ExactChecker, pair: PairState, tracks: dict[str, Track], first_frame: int,
                 sc: StepCheck, budget: list[int], deadline: float | None):
        self.checker, self.pair, self.tracks = checker, pair, tracks
        self.first_frame, self.sc, self.budget, self.deadline = first_frame, sc, budget, deadline
        self.sweeps = (Sweep(checker, pair.a, pair.b, pair.limit_ab, tracks),
                       Sweep(checker, pair.b, pair.a, pair.limit_ba, tracks))
        self.first: dict[str, Any] | None = None
        self.touching = False
        """Whether the last interval ended with a point within a motion step of its limit: the
        surfaces' gap is not asked for then (it would be about 0, and in contact it is the
        slowest query)."""

    def over_budget(self) -> bool:
        if self.deadline is not None and time.perf_counter() > self.deadline:
            raise CheckDeadline(f"step not judged by its deadline ({self.budget[0]} rounds of measurement)")
        self.budget[0] += 1
        return self.budget[0] > self.checker.config.max_poses

    def measure(self, sweep: Sweep, idx: np.ndarray) -> None:
        """Measure points ``idx`` of ``sweep`` where they are: update the maxima, the counts, the
        first violation and their clearances."""
        if not len(idx):
            return
        sd = sweep.depth(idx)
        excess = sd - sweep.limit[idx]
        sc, pair, k = self.sc, self.pair, sweep.k
        s = sweep.s[idx]
        deepest = int(np.argmax(sd))
        if sd[deepest] > sc.max_penetration:
            sc.max_penetration, sc.max_frame = float(sd[deepest]), self.first_frame + k
            sc.max_part, sc.max_moving_part = pair.b, pair.a
        over = excess > ROUND_OFF * self.checker.units
        sc.violations += int(over.sum())
        new = np.flatnonzero(over & ~sweep.post[idx])
        if len(new):
            j = new[np.argmin(s[new])]
            if self.first is None or (k, float(s[j])) < (self.first["frame"] - self.first_frame, self.first["s"]):
                self.first = {"frame": self.first_frame + k, "s": float(s[j]), "moving": pair.a, "other": pair.b,
                              "penetration": float(sd[j]), "threshold": pair.threshold, "excess": float(excess[j])}
            sweep.post[idx[new]] = True
        sweep.r[idx] = -excess

    def pose(self, k: int, s: float) -> np.ndarray:
        """(4, 4) part a's pose in part b's assembled coordinates at parameter s of interval k (a
        part with no track is still, at its assembled pose)."""
        ta, tb = self.tracks.get(self.pair.a), self.tracks.get(self.pair.b)
        Ta = np.eye(4) if ta is None else ta.pose(k, s)
        if tb is None:
            return Ta
        Tb = tb.pose(k, s)
        inv = np.eye(4)
        inv[:3, :3] = Tb[:3, :3].T
        inv[:3, 3] = -Tb[:3, :3].T @ Tb[:3, 3]
        return inv @ Ta

    def box_gap(self, T: np.ndarray) -> float:
        """Distance between the two parts' bounding boxes with part a at pose ``T`` in b's
        frame: a lower bound of their surfaces' [input units]."""
        ga, gb = self.checker.geom(self.pair.a), self.checker.geom(self.pair.b)
        corners = trimesh.bounds.corners(ga.bounds) @ T[:3, :3].T + T[:3, 3]
        return float(np.linalg.norm(np.maximum(np.maximum(gb.bounds[0] - corners.max(axis=0),
                                                          corners.min(axis=0) - gb.bounds[1]), 0.0)))

    def surface_gap(self, k: int, s: float) -> float:
        """Exact distance between the two parts' surfaces at parameter s of interval k (0 when
        they touch or cross), or the distance between their bounding boxes where those are apart
        (a lower bound, with no query)."""
        T = self.pose(k, s)
        box = self.box_gap(T)
        if box > 0.0:
            return box
        ga, gb = self.checker.geom(self.pair.a), self.checker.geom(self.pair.b)
        ga.fcl.setTransform(fcl.Transform(T[:3, :3], T[:3, 3]))
        gb.fcl.setTransform(fcl.Transform())
        return max(float(fcl.distance(ga.fcl, gb.fcl, fcl.DistanceRequest(), fcl.DistanceResult())), 0.0)

    def fastest(self, k: int) -> float:
        """Bound on how much any point's distance from the other part's surface changes over
        interval k [input units]: each moving part's shift plus its turn times its reach."""
        return sum(float(t.speed[k] + t.angle[k] * t.reach[k]) for t in self.tracks.values())

    def interval(self, k: int, last: bool) -> bool:
        """Check interval k from its first frame on; returns False once over budget.

        Where the two parts' bounding boxes stay apart by more than the interval can close, no
        point is measured. While the surfaces are apart it walks poses common to every point: at
        each, the surfaces' exact gap g gives every point at least g plus its limit of clearance
        (no point is inside the other, the motion having come from a measured pose), the points
        due are measured, and the next pose is where the first point could be due, each point
        taken to move as fast as the fastest. Once they touch, each point goes on at its own pace
        to the interval's end."""
        for sw in self.sweeps:
            sw.begin(k)
        reach = self.fastest(k)
        clear = self.box_gap(self.pose(k, 0.0)) - reach
        if clear > 0.0 and not last:
            for sw in self.sweeps:  # at the end every point is at least `clear` from the other surface
                sw.r = sw.limit + clear
                sw.travel += reach
            return True
        s = 0.0
        while True:
            if self.over_budget():
                return False
            apart = not (k == 0 and s == 0.0)  # the run's first pose may have a part inside the other
            self.sc.poses_checked += int(s > 0.0)
            gap = self.surface_gap(k, s) if apart and not self.touching else 0.0
            for sw in self.sweeps:
                if gap > 0.0:
                    np.maximum(sw.r, sw.limit + gap, out=sw.r)
                due = (sw.r <= 0.0) & ~sw.post if s > 0.0 else (sw.r <= 0.0) | sw.post
                self.measure(sw, np.flatnonzero(due))
            if last or reach <= 0.0:
                return True
            if (apart or self.touching) and gap <= 0.0:
                return self.own_pace()
            ds = min(float(np.min(np.maximum(sw.r[~sw.post], 0.0), initial=np.inf)) for sw in self.sweeps) / reach
            ds = min(max(ds, self.checker.motion_step / reach), 1.0 - s)
            for sw in self.sweeps:
                sw.s[:] = s + ds
                sw.r -= ds * reach
                sw.travel += ds * reach
            s += ds
            if s >= 1.0:
                return True

    def own_pace(self) -> bool:
        """Every point from where it is to the interval's end at its own pace: after a measurement
        it goes on by max(its clearance, motion_step) and is measured there; False once over
        budget."""
        for sw in self.sweeps:
            sw.rate = sw.rates(np.arange(len(sw.points)))
            live = np.flatnonzero(~sw.post & (sw.s < 1.0))
            todo = sw.move(live, np.maximum(sw.r[live], np.where(sw.r[live] <= 0.0, sw.step, 0.0)))
            while len(todo):
                if self.over_budget():
                    return False
                self.sc.poses_checked += 1
                self.measure(sw, todo)
                todo = todo[~sw.post[todo]]
                todo = sw.move(todo, np.maximum(sw.r[todo], sw.step))
        self.touching = any(bool(np.any((sw.r - sw.limit)[~sw.post] <= sw.step)) for sw in self.sweeps)
        return True


def walk_pair(checker: ExactChecker, pair: PairState, run: list[dict[str, np.ndarray]],
              motions: dict[str, list[Motion]], pivots: dict[str, np.ndarray], first_frame: int, sc: StepCheck,
              budget: list[int], deadline: float | None = None) -> dict[str, Any] | None:
    """Check one pair along a run of well-formed frames, interval by interval (``Walk``): both
    directions (a's points in b, b's in a), from the run's first frame to its last. Updates
    ``sc``'s maxima and counts; returns the pair's first violation (the earliest frame and
    parameter), or None.

    Args:
        run: the frames, part id -> (4, 4) pose of each moving part.
        motions: moving part id -> its motion over each interval of ``run`` (len(run) - 1).
        pivots: moving part id -> the point of it on a straight line (assembled coordinates).
        first_frame: the index of ``run[0]`` among the step's frames.
        budget: [poses and rounds of measurement so far in the step]; updated. Past
            ``CheckConfig.max_poses`` the walk stops (the caller reports the step unchecked).
        deadline: a ``time.perf_counter()`` past which the walk raises ``CheckDeadline``.
    """
    tracks = {p: Track(motions[p], run[-1][p], pivots[p]) for p in (pair.a, pair.b) if p in motions}
    walk = Walk(checker, pair, tracks, first_frame, sc, budget, deadline)
    intervals = len(run) - 1
    for k in range(intervals + 1):
        if not walk.interval(k, last=k == intervals):
            break
    return walk.first
