"""The plan file (schema ``asmwarp.plan/1``, ``asmwarp/schemas/plan.schema.json``) as typed data.

``Plan`` is a plan's header and its two lists of ``Step``: the removals, and the assembly steps
where they were planned. A step's frames are (4, 4) arrays, its status a ``Status``.
``Plan.from_dict`` checks the structure once and raises one ``InputError`` that names the file and
what is wrong, so that every reader (render, USD export, the instruction sheet) gets the same
checked data with the same messages; ``to_dict`` gives back the JSON of a plan the planner wrote,
keys this module does not know included (``extra``). (A plan written by hand for a reader may
leave out header keys; they come back with their defaults.) The planner writes its plans through ``Plan`` too
(``disassembly.removal_plan``).

The independent checker (``asmwarp.check``) judges the raw JSON (``read_plan``) itself: it must
list every problem of a malformed plan, where a reader stops at the first.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from asmwarp.errors import InputError
from asmwarp.io import atomic_write_json
from asmwarp.parts import BUILTIN_PREFIX
from asmwarp.status import OK_STATUSES, PLAN_STATUSES, Status

PLAN_SCHEMA = "asmwarp.plan/1"
"""The ``schema`` tag of every plan file."""
RIGID_TOLERANCE = 1e-5
"""Largest entry of |R^T R - I|, |det R - 1| and |last row - (0 0 0 1)| of a rigid frame [-]; the
checker's identity test of frame 0 uses it for R, and times the assembly's bounding-box diagonal
for t."""
PHASE_KEYS = {"disassembly": "disassembly", "assembly": "assembly_steps"}
"""The plan's key of each phase's steps."""

STEP_KEYS = ("parts", "status", "reason", "frames", "times", "actions", "depth", "nodes_expanded", "sim_steps",
             "max_penetration", "penetration_threshold", "rejected_candidates", "time_s", "directions_tried",
             "depth_reached", "blocking")
"""A step's keys that ``Step`` holds as fields, in the order a file lists them."""
DIAGNOSIS_KEYS = ("directions_tried", "depth_reached", "blocking")
"""A step's keys that say why its search did not succeed: ``to_dict`` writes them only then."""
PLAN_KEYS = ("schema", "assembly", "parts", "status", "planner", "config", "seed", "device", "time_s",
             "disassembly", "assembly_steps")
"""A plan's keys that ``Plan`` holds as fields, in the order a file lists them (the rest: ``extra``)."""


def parse_matrix(value: Any) -> tuple[np.ndarray | None, str]:
    """A (4, 4) rigid transform from JSON, or (None, the reason it is none)."""
    try:
        T = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None, "is not a 4x4 array of numbers"
    if T.shape != (4, 4):
        return None, f"has shape {T.shape}, not 4x4"
    if not np.all(np.isfinite(T)):
        return None, "has NaN or infinite entries"
    not_rigid = "is not a rigid transform (not rigid: {})"
    err_row = float(np.max(np.abs(T[3] - [0.0, 0.0, 0.0, 1.0])))
    if err_row > RIGID_TOLERANCE:
        return None, not_rigid.format(f"last row {T[3].tolist()} is not [0, 0, 0, 1]")
    R = T[:3, :3]
    err_orth = float(np.max(np.abs(R.T @ R - np.eye(3))))
    if err_orth > RIGID_TOLERANCE:
        return None, not_rigid.format(f"rotation is not orthonormal, max |R^T R - I| = {err_orth:.3g} > "
                                      f"{RIGID_TOLERANCE:g}")
    det = float(np.linalg.det(R))
    if abs(det - 1.0) > RIGID_TOLERANCE:
        return None, not_rigid.format(f"det R = {det:.6g}, not +1, a reflection")
    return T, ""


def read_plan(path: str | os.PathLike) -> dict:
    """A plan file's JSON, its schema tag checked. Raises InputError."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "does not exist")
    try:
        plan = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(path, f"is not a readable JSON plan ({exc})") from exc
    if not isinstance(plan, dict) or plan.get("schema") != PLAN_SCHEMA:
        raise InputError(path, f"is not an asmwarp plan (expected schema {PLAN_SCHEMA!r})")
    return plan


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


@dataclass
class Step:
    """One step of a plan: a removal, or an assembly step (the schema's ``step``), in the input
    assembly's units and frame."""

    parts: list[str]
    """The moving part ids (one, or a group)."""
    status: Status
    frames: list[dict[str, np.ndarray]]
    """Per saved frame, moving part id -> (4, 4) assembled -> current transform; frame 0 is the
    identity of a removal."""
    actions: list[dict]
    """The schema's ``action`` objects, in order, each with integer ``start_frame``/``end_frame``."""
    depth: int
    nodes_expanded: int
    sim_steps: int
    max_penetration: float
    """Largest SDF penetration along the path [input units]."""
    penetration_threshold: dict[str, float] = field(default_factory=dict)
    """Fixed part id -> adaptive threshold [input units]."""
    times: list[float] | None = None
    """Simulated time of each frame [s] (removals)."""
    rejected_candidates: int | None = None
    """Paths that reached a disassembled state and failed the strict check (removals)."""
    time_s: float | None = None
    reason: str | None = None
    """Why an unplanned assembly step has no connection."""
    directions_tried: list[str] | None = None
    """The actions the search tried (written for a step that did not succeed: ``DIAGNOSIS_KEYS``)."""
    depth_reached: int | None = None
    """The deepest node the search reached (written likewise)."""
    blocking: dict[str, list[str]] | None = None
    """Action label -> the parts touched while pushing (written likewise)."""
    extra: dict = field(default_factory=dict)
    """Keys of the step this class does not know, kept for ``to_dict``."""

    @property
    def success(self) -> bool:
        """Whether its parts came out (``OK_STATUSES``)."""
        return self.status in OK_STATUSES

    @classmethod
    def from_dict(cls, d: Any, source: str | os.PathLike, where: str) -> Step:
        """The step of JSON object ``d``; raises InputError naming ``source`` and ``where``
        (for example "disassembly step 2") at the first thing wrong with its structure."""
        if not isinstance(d, dict):
            raise InputError(source, f"{where} is not an object")
        parts = d.get("parts")
        if not isinstance(parts, list) or not parts or not all(isinstance(p, str) for p in parts):
            raise InputError(source, f"{where} has no list of moving part ids")
        if d.get("status") not in Status.values():
            raise InputError(source, f"{where} has status {d.get('status')!r}, not one of {', '.join(Status.values())}")
        raw_frames = d.get("frames", [])
        if not isinstance(raw_frames, list):
            raise InputError(source, f"{where}: frames is not a list")
        frames = []
        for f, frame in enumerate(raw_frames):
            if not isinstance(frame, dict):
                raise InputError(source, f"{where} frame {f} is not an object of part id -> 4x4")
            missing = [p for p in parts if p not in frame]
            if missing:
                raise InputError(source, f"{where} frame {f} has no pose of moving part(s) {', '.join(missing)}")
            poses = {}
            for pid, value in frame.items():
                matrix, reason = parse_matrix(value)
                if matrix is None:
                    raise InputError(source, f"{where} frame {f} part {pid!r}: the pose {reason}")
                poses[str(pid)] = matrix
            frames.append(poses)
        actions = d.get("actions") or []
        if not isinstance(actions, list):
            raise InputError(source, f"{where}: actions is not a list")
        for a, action in enumerate(actions):
            if not (isinstance(action, dict) and _is_int(action.get("start_frame")) and _is_int(action.get("end_frame"))):
                raise InputError(source, f"{where} action {a} has no integer start_frame and end_frame")
        known = {k: d[k] for k in STEP_KEYS if k in d and k not in ("parts", "status", "frames", "actions")}
        return cls(parts=list(parts), status=Status(d["status"]), frames=frames, actions=list(actions),
                   **{"depth": 0, "nodes_expanded": 0, "sim_steps": 0, "max_penetration": 0.0, **known},
                   extra={k: v for k, v in d.items() if k not in STEP_KEYS})

    def to_dict(self) -> dict:
        """The step as the plan file's JSON object (an optional key only where it is set)."""
        d = {"parts": self.parts, "status": self.status.value}
        if self.reason is not None:
            d["reason"] = self.reason
        d["frames"] = [{pid: np.asarray(m).tolist() for pid, m in f.items()} for f in self.frames]
        if self.times is not None:
            d["times"] = self.times
        d.update(actions=self.actions, depth=self.depth, nodes_expanded=self.nodes_expanded, sim_steps=self.sim_steps,
                 max_penetration=self.max_penetration, penetration_threshold=self.penetration_threshold)
        for key in ("rejected_candidates", "time_s") + (() if self.success else DIAGNOSIS_KEYS):
            if getattr(self, key) is not None:
                d[key] = getattr(self, key)
        d.update(self.extra)
        return d


@dataclass
class Plan:
    """A plan: what was planned (``assembly``, ``parts``, ``planner``, ``config``, ...), how it
    ended (``status``) and its steps."""

    assembly: dict
    """The schema's ``assembly``: ``name`` and ``source`` (a folder, or ``builtin:NAME``), and where
    known the units (``units_per_sim_unit``, ``sim_center``, ``meters_per_unit``, ``units``) and
    the solids repaired on reading."""
    parts: list[str]
    """Every part id of the assembly."""
    status: Status | None
    """How the plan ended; None only in a plan written by hand for a reader (the planner writes
    one always, and the checker requires it)."""
    planner: str
    config: dict
    """Every parameter used (``PlanConfig.to_dict``)."""
    seed: int | None
    device: str
    time_s: float
    """Wall-clock time of the whole job [s]."""
    disassembly: list[Step] | None
    """The removal steps in order (None only in a plan written by hand with assembly steps alone)."""
    assembly_steps: list[Step] | None = None
    """The assembly steps (Algorithm 3), where they were planned."""
    extra: dict = field(default_factory=dict)
    """The plan's other keys (``sequence``, ``setup``, ``overlaps_at_rest``, ``check``, ``error``
    and any a later writer adds), kept for ``to_dict``."""

    @classmethod
    def from_dict(cls, d: Any, source: str | os.PathLike = "<plan>") -> Plan:
        """The plan of JSON object ``d``; raises InputError naming ``source`` at the first thing
        wrong with its structure."""
        if not isinstance(d, dict) or d.get("schema") != PLAN_SCHEMA:
            raise InputError(source, f"is not an asmwarp plan (expected schema {PLAN_SCHEMA!r})")
        info = d.get("assembly")
        if not isinstance(info, dict):
            raise InputError(source, "has no assembly object")
        parts = d.get("parts")
        if not isinstance(parts, list) or not all(isinstance(p, str) for p in parts):
            raise InputError(source, "has no list of part ids (parts)")
        if d.get("status") is not None and d.get("status") not in PLAN_STATUSES:
            raise InputError(source, f"has status {d.get('status')!r}, not one of {', '.join(PLAN_STATUSES)}")
        lists = {}
        for phase, key in PHASE_KEYS.items():
            raw = d.get(key)
            if raw is None:
                lists[key] = None
                continue
            if not isinstance(raw, list):
                raise InputError(source, f"has no list {key!r} of steps")
            lists[key] = [Step.from_dict(s, source, f"{phase} step {k}") for k, s in enumerate(raw, start=1)]
        status = None if d.get("status") is None else Status(d["status"])
        return cls(assembly=dict(info), parts=list(parts), status=status, planner=str(d.get("planner", "")),
                   config=d.get("config") or {}, seed=d.get("seed"), device=str(d.get("device", "")),
                   time_s=float(d.get("time_s", 0.0)), disassembly=lists["disassembly"],
                   assembly_steps=lists["assembly_steps"], extra={k: v for k, v in d.items() if k not in PLAN_KEYS})

    @classmethod
    def of(cls, plan: Plan | dict, source: str | os.PathLike = "<plan>") -> Plan:
        """``plan`` itself, or the plan of its JSON (``from_dict``)."""
        return plan if isinstance(plan, Plan) else cls.from_dict(plan, source)

    @classmethod
    def load(cls, plan: Plan | dict | str | os.PathLike) -> tuple[Plan, str]:
        """(the plan, the name errors give it) of a Plan, a plan's JSON (named "<plan>") or the
        path of a plan file (named by its path; ``read``)."""
        if isinstance(plan, (Plan, dict)):
            return cls.of(plan), "<plan>"
        return cls.read(plan), str(plan)

    @classmethod
    def read(cls, path: str | os.PathLike) -> Plan:
        """The plan in file ``path``. Raises InputError naming it."""
        return cls.from_dict(read_plan(path), path)

    def to_dict(self) -> dict:
        """The plan as its file's JSON object."""
        d = {"schema": PLAN_SCHEMA, "assembly": self.assembly, "parts": self.parts}
        if self.status is not None:
            d["status"] = self.status.value
        d.update(planner=self.planner, config=self.config, seed=self.seed, device=self.device, time_s=self.time_s)
        for key in PHASE_KEYS.values():
            if getattr(self, key) is not None:
                d[key] = [s.to_dict() for s in getattr(self, key)]
        d.update(self.extra)
        return d

    def write(self, path: str | os.PathLike) -> Path:
        """Write the plan file atomically."""
        return atomic_write_json(path, self.to_dict())

    def steps(self, phase: str, source: str | os.PathLike = "<plan>") -> list[Step]:
        """The steps of ``phase`` (``PHASE_KEYS``), perhaps none; raises InputError naming
        ``source`` where the plan has no such list."""
        if phase not in PHASE_KEYS:
            raise ValueError(f"phase must be one of {tuple(PHASE_KEYS)}, got {phase!r}")
        steps = self.disassembly if phase == "disassembly" else self.assembly_steps
        if steps is None:
            raise InputError(source, f"has no list {PHASE_KEYS[phase]!r} of steps")
        return steps

    def load_assembly(self, override: str | os.PathLike | None = None):
        """The assembly this plan refers to (``assembly.source``), or the folder ``override``
        names: in its input frame and units, open meshes accepted. Raises InputError where the
        source is missing or cannot be read."""
        return load_plan_assembly({"assembly": self.assembly}, override)


def load_plan_assembly(plan: dict, override: str | os.PathLike | None = None):
    """The assembly a plan's JSON refers to (``assembly.source``: a folder, or ``builtin:NAME``),
    or the folder ``override`` names: in its input frame and units (no normalisation), open meshes
    accepted. Raises InputError where the source is missing, unknown or cannot be read."""
    from asmwarp.assembly import load_assembly
    from asmwarp.fixtures import builtin_assembly

    if override is not None:
        return load_assembly(override, allow_open=True)
    info = plan.get("assembly") if isinstance(plan, dict) else None
    source = info.get("source") if isinstance(info, dict) else None
    if not isinstance(source, str) or not source:
        raise InputError("<plan>", "names no assembly source (assembly.source); pass the assembly folder explicitly")
    if source.startswith(BUILTIN_PREFIX):
        return builtin_assembly(source)
    if not Path(source).exists():
        raise InputError(source, "the plan's assembly source does not exist (it was built in code, or moved); pass "
                                 "the assembly folder explicitly")
    return load_assembly(source, allow_open=True)
