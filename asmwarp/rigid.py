"""Rigid groups: parts that move as one body through a whole plan (issue 30).

Real CAD holds parts that cannot come apart, or need not: a bought ball bearing (balls between
two races), a vendor's servo whose connector is drawn overlapping its body. A sequence planner
that treats each solid as a part either refuses such a product (the overlap) or stops at it (the
balls). Here such parts form one rigid group, named after the sub-assembly of the CAD tree that
holds them, and every removal moves the group whole:

* ``--rigid PATTERN`` (``fnmatch`` glob, case-sensitive) names sub-assemblies of a STEP file's
  product tree by instance or product name (``Bearing*``): each matching node's parts are one
  group. For an input with no tree (a folder, a USD stage), the pattern matches part ids, and
  the matching parts are one group named after the pattern.
* Parts that overlap by more than ``PrepareConfig.overlap_fraction`` of a volume (refused
  otherwise) and sit in one sub-assembly of the tree become the group of the smallest
  sub-assembly that holds both, with the overlap as the reason.

Groups that share a part are one group. A plan lists its groups and why (``rigid_groups``).
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass
from typing import Sequence

from asmwarp.parts import Assembly


@dataclass(frozen=True)
class RigidGroup:
    """Parts that move as one body."""

    name: str
    """The sub-assembly (or the pattern) it is named after."""
    parts: tuple[str, ...]
    """Its part ids, sorted."""
    why: str
    """Why they are one body, in words."""

    def to_dict(self) -> dict:
        return {"name": self.name, "parts": list(self.parts), "why": self.why}


def subassemblies(assembly: Assembly) -> list[tuple[str, tuple[str, ...], tuple[str, ...]]]:
    """Every sub-assembly of the input's product tree (``meta["product_tree"]``, a STEP file's)
    below its root, as (name, the names it matches by, its part ids), outermost first. A node
    is a sub-assembly when it has children; its name is the product it places, else its instance
    name."""
    out = []

    def walk(entry: dict, depth: int) -> tuple[str, ...]:
        parts = tuple(entry.get("parts", ()))
        for child in entry.get("children", ()):
            parts += walk(child, depth + 1)
        if depth > 0 and entry.get("children"):
            names = tuple(n for n in (entry.get("places"), entry.get("name"), entry.get("product")) if n)
            out.append((names[0], names, tuple(sorted(parts))))
        return parts

    for root in assembly.meta.get("product_tree", ()):
        walk(root, 0)
    return sorted(out, key=lambda s: -len(s[2]))


def rigid_groups(assembly: Assembly, patterns: Sequence[str] = (),
                 overlapping: Sequence[tuple[str, str, float]] = ()) -> list[RigidGroup]:
    """The rigid groups of an assembly (see the module docstring).

    Args:
        assembly: the input, with its product tree where it has one.
        patterns: ``--rigid`` globs.
        overlapping: (part a, part b, fraction of a volume) of the pairs that overlap beyond
            the limit (``overlap.volume_overlaps``).

    Raises:
        ValueError: a pattern that matches nothing, or only one part.
    """
    subs = subassemblies(assembly)
    found: list[RigidGroup] = []
    for pattern in patterns:
        matched = [s for s in subs if any(fnmatch.fnmatchcase(n, pattern) for n in s[1])]
        if subs:
            groups = [RigidGroup(name, parts, f"named by --rigid {pattern!r}") for name, _, parts in matched
                      if len(parts) > 1]
        else:
            parts = tuple(sorted(p for p in assembly.part_ids if fnmatch.fnmatchcase(p, pattern)))
            groups = [RigidGroup(pattern, parts, f"named by --rigid {pattern!r}")] if len(parts) > 1 else []
        if not groups:
            where = "sub-assembly of the product tree" if subs else "two or more part ids"
            raise ValueError(f"--rigid {pattern!r} matches no {where}")
        found += groups
    for a, b, fraction in overlapping:
        holding = [s for s in subs if a in s[2] and b in s[2]]
        if holding:
            name, _, parts = holding[-1]  # the smallest (innermost) that holds both
            found.append(RigidGroup(name, parts, f"{a} and {b} overlap by {fraction:.0%} of a volume inside {name}"))
    return _merged(found)


def _merged(groups: list[RigidGroup]) -> list[RigidGroup]:
    """Groups that share a part as one (the first's name, every reason), in a fixed order."""
    out: list[RigidGroup] = []
    for g in groups:
        joined = [o for o in out if set(o.parts) & set(g.parts)]
        for o in joined:
            out.remove(o)
        parts = set(g.parts).union(*(o.parts for o in joined))
        first = joined[0] if joined else g
        whys = list(dict.fromkeys([w for o in joined for w in o.why.split("; ")] + g.why.split("; ")))
        out.append(RigidGroup(first.name, tuple(sorted(parts)), "; ".join(whys)))
    return sorted(out, key=lambda g: g.parts)
