"""Gravity-aware sequences (``asmwarp plan --gravity``): every step removable and standing, with
the fewest grippers (ASAP, Tian et al., ICRA 2024).

A disassembly step takes a part out of the parts present; what is left must stand on the ground
(``asmwarp.stability``), with at most ``GravityConfig.max_grippers - 1`` of its parts held (one
gripper holds the moving part). Reversed, each assembly step inserts its part while the parts
already placed stand so. The finished product must stand too.

The search is depth first over the disassembly tree, with a bound on the parts any step may hold:
0 first, then 1, up to the grippers' limit. The first bound that admits a sequence is the least
largest number of grippers any step needs, as far as the budget let the search look. At a state,
the remainders of every candidate part are checked in one batch (``least_held``); candidates are
tried fewest held first, then smallest first (the sequence queue's order), and each is
path-searched (BFS, every candidate path re-checked by the strict gate) only where its remainder
stands within the bound. A part's removal from one set of parts is searched once, whatever the
bound: the physics is deterministic.

Ground pose: the product keeps one pose throughout, the whole product's. With a base part
(``--base-part``) it is as assembled, ``up`` up, and the base is held throughout by a fixture, not
a gripper. Without one, each of ``ground_poses`` (as assembled, then the most probable resting
poses) in which the whole product stands within the bound is searched in turn: one that cannot
be built standing as drawn may be built on its side or its top. A sub-assembly is never
turned over between steps: parts that only rest on one another would fall apart in the turn.
Each remainder rests on the ground under its own lowest point.

Path planning is the paper's: gravity-free and frictionless, in the assembled frame. It knows no
ground, so a removal whose moving part goes below the ground the parts present stand on (beyond
the paper's collision margin, at a frame) is refused, and the search tries the next candidate.
The part left last is the base part, else the largest (``SequenceConfig.keep_base``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from asmwarp.assembly import Assembly
from asmwarp.bfs import PlannerBfs
from asmwarp.config import GravityConfig, PlanConfig, SequenceConfig, config_to_dict
from asmwarp.disassembly import StrictGate
from asmwarp.errors import InputError
from asmwarp.plan import Step
from asmwarp.planners import run_planner
from asmwarp.search import Budget
from asmwarp.sequence import SequenceResult, checked_plan, sequence_plan
from asmwarp.simulation import Scene
from asmwarp.stability import Hold, Stander, ground_poses, least_held
from asmwarp.status import Status

GRAVITY_PLANNER = "gravity-dfs"
"""The sequence planner's name in a gravity-aware plan."""


@dataclass
class GravityRemoval:
    """One step of a gravity-aware sequence: the part taken out, its removal, and how what is
    left stands."""

    part: int
    step: Step
    hold: Hold


class GravitySearch:
    """One gravity-aware sequence search over a scene (see the module)."""

    def __init__(self, scene: Scene, config: PlanConfig, seq: SequenceConfig, gravity: GravityConfig, *,
                 rotation: bool, rng: np.random.Generator, base: int | None = None, progress=None):
        self.scene, self.config, self.seq, self.gravity = scene, config, seq, gravity
        self.rotation, self.rng, self.base = rotation, rng, base
        self.progress = progress or (lambda message: None)
        self.stander = Stander(scene, gravity)
        self.gate = StrictGate(scene)
        volume = [abs(float(b.mass)) for b in scene.bodies]
        self.order = sorted(range(scene.nparts), key=lambda i: (volume[i], scene.part_ids[i]))
        """Candidates are tried smallest first among those needing as few held parts."""
        self.last = base if base is not None else (self.order[-1] if seq.keep_base else None)
        """The part never removed: the base part, else the largest (``SequenceConfig.keep_base``,
        as the gravity-free planner keeps it), else none (any one part may be the last)."""
        self.removals: dict[tuple[int, frozenset], Step | None] = {}
        self.dead: set[tuple[frozenset, int, int]] = set()
        """(parts present, bound, ground pose) states from which no sequence was found within the bound."""
        self.stuck: tuple[int, dict[str, str]] = (scene.nparts + 1, {})
        """The fewest parts present at a state the search could not get past, and why each part
        could not come out there."""
        self.final: Hold | None = None
        """How the whole product stands (the last assembly step's result)."""
        self.root_pose = np.eye(3)
        """(3, 3) the whole product's ground pose."""
        self.pose_index = 0
        self.bound = 0
        self.attempts = 0
        self.stand_checks = 0

    def run(self, budget: Budget) -> tuple[str, list[GravityRemoval]]:
        """The sequence: status and its removals in order. Each bound on the held parts, 0 first,
        is tried in every ground pose the whole product stands in within it (``ground_poses``'
        order: as assembled first)."""
        every = frozenset(range(self.scene.nparts))
        whole = tuple(sorted(every))
        poses = ground_poses(self.scene, whole, self.gravity, base=self.base)
        for bound in range(self.gravity.max_grippers):
            self.bound = bound
            finals = least_held(self.stander, [(whole, [p]) for p in poses], limit=bound, base=self.base)
            self.stand_checks += len(poses)
            for k, final in enumerate(finals):
                if final.held is None:
                    if k == 0 and self.stuck[0] > len(every):
                        self.stuck = (len(every), {"the finished product": self._falls(final)})
                    continue
                self.progress(f"searching with at most {bound} part(s) held, ground pose {k}")
                self.final, self.root_pose, self.pose_index = final, poses[k], k
                found = self._dfs(every, budget)
                if found is not None:
                    return Status.SUCCESS, found
                if budget.out_of_time():
                    return Status.TIMEOUT, []
        return Status.FAILURE, []

    def _dfs(self, present: frozenset, budget: Budget) -> list[GravityRemoval] | None:
        if len(present) == 1:
            return []
        key = (present, self.bound, self.pose_index)
        if key in self.dead or budget.out_of_time():
            return None
        scene = self.scene
        cands = [p for p in self.order if p in present and p != self.last]
        rests = [tuple(sorted(present - {p})) for p in cands]
        holds = least_held(self.stander, [(r, [self.root_pose]) for r in rests], limit=self.bound, base=self.base)
        self.stand_checks += len(rests)
        why = {}
        ranked = sorted(range(len(cands)), key=lambda k: (holds[k].held is None, holds[k].grippers or 0, k))
        for k in ranked:
            part, hold = cands[k], holds[k]
            if hold.held is None:
                why[scene.part_ids[part]] = self._falls(hold)
                continue
            step = self._removal(part, present, budget)
            if step is None:
                why[scene.part_ids[part]] = "no path out above the ground"
                continue
            rest = self._dfs(frozenset(hold.present), budget)
            if rest is not None:
                return [GravityRemoval(part, step, hold)] + rest
            why[scene.part_ids[part]] = "no sequence for what is left"
        if len(present) < self.stuck[0] or (len(present) == self.stuck[0] and not self.stuck[1]):
            self.stuck = (len(present), why)
        if not budget.out_of_time():
            self.dead.add(key)
        return None

    def _falls(self, hold: Hold) -> str:
        """Why a remainder does not stand: the parts that fell and how far they moved."""
        ids, t = self.scene.part_ids, hold.standing
        moved = ", ".join(f"{ids[i]} {t.moved[i] / self.scene.scale:.3g}" for i in t.fallen)
        return (f"what is left falls with {self.bound} part(s) held: {moved} (moved, input units)"
                + (f"; {', '.join(ids[i] for i in t.disconnected)} touch nothing" if t.disconnected else ""))

    def _removal(self, part: int, present: frozenset, budget: Budget) -> Step | None:
        """The part's removal from the parts present (searched once, whatever the ground pose),
        or None where there is none or it goes through this pose's ground."""
        key = (part, present)
        if key not in self.removals:
            absent = tuple(i for i in range(self.scene.nparts) if i not in present)
            self.removals[key] = None
            self.progress(f"{self.scene.nparts - len(present)} out; searching {self.scene.part_ids[part]}")
            for rotation in ([False, True] if self.rotation else [False]):
                left = budget.left()
                seconds = self.seq.path_time if left is None else min(self.seq.path_time, left)
                if seconds <= 0:
                    break
                problem = self.gate.problem((part,), absent, self.config.search, rotation=rotation)
                self.attempts += 1
                path = run_planner(PlannerBfs.name, problem, self.rng, Budget(seconds=seconds))
                if path.status in (Status.SUCCESS, Status.ALREADY_FREE):
                    self.removals[key] = self.gate.result(problem, path)
                    break
        step = self.removals[key]
        return None if step is None or self._through_ground(step, present) else step

    def _through_ground(self, step: Step, present: frozenset) -> bool:
        """Whether a removal's moving part goes below the ground the parts present stand on, at
        any of its frames (the path planner knows no ground: such a path is refused)."""
        asm, up = self.scene.assembly, self.root_pose[2]
        ground = min(float(np.min(asm.parts[i].mesh.vertices @ up)) for i in present)
        tolerance = self.scene.sim.collision_margin / self.scene.scale  # the paper's margin, input units
        for pid in step.parts:
            hull = np.asarray(asm.parts[asm.index(pid)].mesh.convex_hull.vertices)
            lowest = min(float(np.min((hull @ f[pid][:3, :3].T + f[pid][:3, 3]) @ up)) for f in step.frames)
            if lowest < ground - tolerance:
                return True
        return False


def stability_record(scene: Scene, hold: Hold, pose: np.ndarray, *, moving: bool = True) -> dict:
    """A step's ``stability`` (the plan schema's): the ground pose (4 x 4, input frame -> a world
    whose +z is up and whose ground is z = 0, input units), the parts held by grippers (the base
    is not among them: a fixture holds it), whether what stands does, the largest displacement of
    a free part (input units) and the grippers the step needs (the held parts, and one for the
    moving part unless ``moving`` is False: the finished product). Where nothing stands within
    the bound, the parts that fell."""
    t = hold.standing
    ground = np.eye(4)
    ground[:3, :3] = pose
    ground[:3, 3] = -pose @ scene.center - np.array([0.0, 0.0, t.height / scene.scale])
    ids = scene.part_ids
    held = [ids[i] for i in (hold.held or ()) if i != hold.base]
    record = {"ground_pose": ground.tolist(), "held": held, "stable": hold.held is not None,
              "max_displacement": t.max_displacement / scene.scale,
              "grippers": None if hold.held is None else len(held) + int(moving)}
    if hold.held is None:
        record["fallen"] = [ids[i] for i in t.fallen]
    return record


def plan_gravity(assembly: Assembly, *, scene: Scene, config: PlanConfig, seq: SequenceConfig,
                 gravity: GravityConfig, rotation: bool, rng: np.random.Generator, seed: int | None,
                 base_part: str | None = None, assemble: bool = True, start_poses: dict | None = None,
                 progress=None) -> dict:
    """A gravity-aware plan file's dict (schema asmwarp.plan/1): the removals and assembly steps
    of ``GravitySearch``, each step's ``stability``, the plan's ``max_grippers`` and its
    ``gravity`` block (the configuration, the base part and how the finished product stands),
    re-checked whole by the independent checker (``checked_plan``), stability included.

    Raises:
        InputError: ``base_part`` is not a part of the assembly.
    """
    t0 = time.perf_counter()
    if base_part is not None and base_part not in scene.part_ids:
        raise InputError(assembly.source or assembly.name, f"--base-part {base_part!r} is not one of its parts "
                         f"({', '.join(scene.part_ids)})")
    base = None if base_part is None else scene.part_ids.index(base_part)
    search = GravitySearch(scene, config, seq, gravity, rotation=rotation, rng=rng, base=base, progress=progress)
    status, removals = search.run(Budget(seconds=seq.sequence_time))
    ids = scene.part_ids
    out = {r.part for r in removals}
    remaining = [ids[i] for i in range(scene.nparts) if i not in out]
    result = SequenceResult(status=status, steps=[r.step for r in removals], remaining=remaining,
                            reasons=search.stuck[1] if status != Status.SUCCESS else {}, blocked_by={}, precedence={},
                            attempts=search.attempts, time_s=time.perf_counter() - t0, planner=GRAVITY_PLANNER,
                            path_planner=PlannerBfs.name)
    plan = sequence_plan(assembly, result, config=config, seed=seed, device=scene.device, scene=scene,
                         assemble=assemble, start_poses=start_poses)
    records = {tuple(r.step.parts): stability_record(scene, r.hold, search.root_pose) for r in removals}
    for step in plan["disassembly"] + plan.get("assembly_steps", []):
        step["stability"] = records[tuple(step["parts"])]
    plan["max_grippers"] = max((r["grippers"] for r in records.values()), default=1)
    plan["gravity"] = {"config": config_to_dict(gravity), "base_part": base_part, "held_bound": search.bound,
                       "stand_checks": search.stand_checks,
                       "final": stability_record(scene, search.final, search.root_pose, moving=False) if search.final else None}
    return checked_plan(plan, assembly)


def stability_summary(plan: dict) -> list[str]:
    """A gravity-aware plan in lines for the command line: the grippers it needs and the base's
    fixture, then each step that holds parts (assembly order), or that no sequence stands."""
    gravity = plan["gravity"]
    base = f", {gravity['base_part']} held by a fixture" if gravity.get("base_part") else ""
    if plan["status"] not in (Status.SUCCESS, Status.DISASSEMBLED):
        return [f"  gravity: no sequence whose every step stands with at most {gravity['config']['max_grippers']} "
                f"gripper(s){base}"]
    steps = plan.get("assembly_steps") or plan["disassembly"]
    return [f"  gravity: at most {plan['max_grippers']} gripper(s) at a time{base}"] + [
        f"  placing {'+'.join(s['parts'])}: hold {', '.join(s['stability']['held'])}"
        for s in steps if (s.get("stability") or {}).get("held")]


__all__ = ["GRAVITY_PLANNER", "GravityRemoval", "GravitySearch", "plan_gravity", "stability_record",
           "stability_summary"]
