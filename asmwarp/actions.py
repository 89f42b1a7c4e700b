"""The discrete action sets of the paper (§4.2): unit forces, and unit torques with rotation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from asmwarp.config import SearchConfig

AXES = (("z", 2), ("y", 1), ("x", 0))
"""Axis order of the official code's action list: +z, -z, +y, -y, +x, -x."""


@dataclass(frozen=True)
class Action:
    """A constant acceleration given to the moving body for a whole push (the official code's
    action: the simulator applies it times the body's mass matrix)."""

    label: str
    """For example '+z' or 'torque -x'."""
    kind: str
    """'force' or 'torque'."""
    axis: tuple[float, float, float]
    """Unit direction, world frame (simulation frame = input frame up to scale)."""
    magnitude: float
    """Linear acceleration [unit/s^2] for a force, angular acceleration [rad/s^2] for a torque."""

    @property
    def force(self) -> tuple[float, float, float]:
        a = np.asarray(self.axis) * (self.magnitude if self.kind == "force" else 0.0)
        return tuple(float(x) for x in a)

    @property
    def torque(self) -> tuple[float, float, float]:
        a = np.asarray(self.axis) * (self.magnitude if self.kind == "torque" else 0.0)
        return tuple(float(x) for x in a)

    def to_dict(self) -> dict:
        return {"kind": self.kind, "axis": list(self.axis), "magnitude": self.magnitude, "label": self.label}


def action_set(config: SearchConfig, *, rotation: bool) -> list[Action]:
    """6 unit forces along +-x, +-y, +-z, plus 6 torques about them when ``rotation``."""
    actions = []
    kinds = [("force", config.force)] + ([("torque", config.torque)] if rotation else [])
    for kind, mag in kinds:
        for name, i in AXES:
            for sign in (1.0, -1.0):
                axis = [0.0, 0.0, 0.0]
                axis[i] = sign
                prefix = "" if kind == "force" else "torque "
                actions.append(Action(f"{prefix}{'+' if sign > 0 else '-'}{name}", kind, tuple(axis), mag))
    return actions


def random_action(config: SearchConfig, rng: np.random.Generator, *, rotation: bool) -> Action:
    """A random unit wrench (BK-RRT): a direction uniform on the sphere in R^3, or in R^6 split
    into a force part (x force) and a torque part (x torque), as the official code."""
    dim = 6 if rotation else 3
    v = rng.normal(size=dim)
    v /= np.linalg.norm(v)
    if not rotation:
        return Action("random", "force", tuple(float(x) for x in v), config.force)
    return Action("random", "wrench", tuple(float(x) for x in v), 1.0)


def wrench(action: Action, config: SearchConfig) -> tuple[tuple, tuple]:
    """(force, torque) vectors of an action, world frame: the linear [unit/s^2] and angular
    [rad/s^2] accelerations it gives the body (``WorldSpec.force/torque``)."""
    if action.kind == "wrench":
        v = np.asarray(action.axis)
        return tuple(v[:3] * config.force), tuple(v[3:] * config.torque)
    return action.force, action.torque
