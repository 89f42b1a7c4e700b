"""What the independent checker (``asmwarp.check``) reports: per step and per plan."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from asmwarp.config import CheckConfig, SimConfig


@dataclass
class StepCheck:
    """The check of one step of a plan.

    Lengths are in the input assembly's units.
    """

    index: int
    """Position of the step in its list."""
    kind: str
    """``"disassembly"`` (from ``plan["disassembly"]``) or ``"assembly"`` (``plan["assembly_steps"]``)."""
    parts: list[str]
    """The moving part ids."""
    status: str
    """The step's status as the plan states it."""
    frames: int = 0
    """Number of frames in the step."""
    frames_checked: int = 0
    """Frames whose penetration was measured (malformed frames are skipped)."""
    poses_checked: int = 0
    """Poses between frames where a pair was checked, summed over pairs (``asmwarp.check_walk``:
    a pose common to every point of the pair, or a round that measures each point due at its
    own)."""
    max_penetration: float = 0.0
    """Largest penetration depth over all frames and pairs [input units]."""
    max_frame: int | None = None
    """Frame index where ``max_penetration`` occurred (None when nothing penetrates)."""
    max_part: str | None = None
    """The other part of the pair where ``max_penetration`` occurred."""
    max_moving_part: str | None = None
    """The moving part of that pair."""
    threshold: dict[str, float] = field(default_factory=dict)
    """Other part id -> allowed penetration [input units] (the smallest over the moving parts)."""
    initial_penetration: dict[str, float] = field(default_factory=dict)
    """Other part id -> penetration in the assembled state [input units]."""
    violations: int = 0
    """Number of measurements of a point beyond its limit."""
    first_violation: dict[str, Any] | None = None
    """``{frame, moving, other, penetration, threshold}`` of the first violation, if any."""
    separated: bool | None = None
    """Whether the step's end pose (disassembly: last frame; assembly: first frame) is a
    disassembled state; None when it could not be tested."""
    separation_required: bool = False
    """Whether ``separated`` must be True for the plan to be valid."""
    separation_detail: str = ""
    """Why the end pose is not separated (empty when it is)."""
    problems: list[str] = field(default_factory=list)
    """What is wrong with this step (empty when it is valid)."""
    time_s: float = 0.0
    """Wall-clock time of this step's check [s]."""

    @property
    def valid(self) -> bool:
        return not self.problems

    @property
    def label(self) -> str:
        return f"{self.kind} step {self.index} [{', '.join(self.parts)}]"


@dataclass
class CheckReport:
    """The result of ``check_plan``. Lengths are in the input assembly's units."""

    valid: bool
    """True when no problem was found."""
    assembly: str
    """Name of the assembly checked against."""
    plan_status: str
    """The plan's top-level status."""
    steps: list[StepCheck]
    """Per-step results: disassembly steps, then assembly steps."""
    max_penetration: float
    """Largest penetration over all steps [input units]."""
    problems: list[str]
    """Every problem: plan-level ones, then each step's (prefixed with the step)."""
    notes: list[str] = field(default_factory=list)
    """Remarks that do not invalidate the plan."""
    units_per_sim_unit: float = 1.0
    """Input units per simulation unit, from the assembly's size [input unit / sim unit]."""
    collision_margin: float = SimConfig().collision_margin
    """The simulator's margin the thresholds use [sim unit]."""
    tolerance: float = CheckConfig().tolerance
    """The checker's sampling allowance beyond the paper's threshold [sim unit]."""
    points_per_part: dict[str, int] = field(default_factory=dict)
    """Surface points used for each part [-]."""
    time_s: float = 0.0
    """Wall-clock time of the check [s]."""

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON dict of the report (numbers as Python floats)."""
        d = asdict(self)
        for s, sd in zip(self.steps, d["steps"]):
            sd["valid"] = s.valid
        return d

    def format(self) -> str:
        """A readable multi-line summary."""
        frames = sum(s.frames_checked for s in self.steps)
        poses = sum(s.poses_checked for s in self.steps)
        head = "VALID" if self.valid else "INVALID"
        lines = [
            f"plan check: {head}  assembly {self.assembly!r}, plan status {self.plan_status}, "
            f"{len(self.steps)} step(s), {frames} frame(s) and {poses} pose(s) between them checked, "
            f"max penetration {self.max_penetration:.6g} ({self.time_s:.2f} s)"
        ]
        u = self.units_per_sim_unit
        lines.append(
            f"  limit per point = max(its depth at rest, 0) + ({self.collision_margin:g} + {self.tolerance:g}) x {u:g}"
            f" = max(depth at rest, 0) + {(self.collision_margin + self.tolerance) * u:.6g}"
        )
        for s in self.steps:
            mark = "ok " if s.valid else "BAD"
            if s.max_frame is not None:
                thr = s.threshold.get(s.max_part, float("nan"))
                where = f" at frame {s.max_frame} ({s.max_moving_part} vs {s.max_part}, threshold {thr:.6g})"
            else:
                where = ""
            if s.separated is None:
                sep = "separation not tested"
            else:
                sep = "separated" if s.separated else f"NOT separated ({s.separation_detail})"
                if not s.separation_required:
                    sep += " (not required)"
            lines.append(
                f"  {mark} {s.label} {s.status}: {s.frames_checked}/{s.frames} frames, "
                f"max penetration {s.max_penetration:.6g}{where}, {sep}"
            )
            for p in s.problems:
                lines.append(f"      - {p}")
        plan_level = [p for p in self.problems if not p.startswith(("disassembly step", "assembly step"))]
        if plan_level:
            lines.append("  plan problems:")
            lines.extend(f"    - {p}" for p in plan_level)
        if self.notes:
            lines.append("  notes:")
            lines.extend(f"    - {n}" for n in self.notes)
        return "\n".join(lines)
