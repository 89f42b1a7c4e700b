"""What a plan and each of its steps report (``Status``), and the string enum that it and the
configuration's named choices are built on (``StrEnum``).

A member is its value wherever a string is expected: it compares and hashes as the string, and
``str()``, f-strings and JSON give the value, so a plan file read back as plain strings compares
equal to the enums that wrote it.
"""

from __future__ import annotations

import enum


class StrEnum(str, enum.Enum):
    """A string enum whose members format as their values, on Python 3.10 as on 3.11 (where a
    plain ``(str, Enum)`` member formats as ``Class.NAME``, and ``enum.StrEnum`` is 3.11's)."""

    __str__ = str.__str__
    __format__ = str.__format__

    @classmethod
    def values(cls) -> tuple[str, ...]:
        """Every member's value, in definition order (for argparse's ``choices`` and messages)."""
        return tuple(m.value for m in cls)


class Status(StrEnum):
    """The outcome of a path search, of a plan's step, or of the whole plan (schema asmwarp.plan/1)."""

    SUCCESS = "success"
    """A step: its parts came out (a removal) or went in (an assembly step, its path from the
    start pose planned). A plan: taken apart, every assembly step planned."""
    ALREADY_FREE = "already_free"
    """A removal whose parts were already apart from the rest: no motion needed."""
    DISASSEMBLED = "disassembled"
    """A plan taken apart completely, with some assembly step ``UNPLANNED``."""
    FAILURE = "failure"
    """A plan that stopped before every part was out (or whose claimed success failed the final
    strict check); a step the search gave up on."""
    TIMEOUT = "timeout"
    """The budget ran out."""
    EXHAUSTED = "exhausted"
    """The search space (up to its depth) was explored without success."""
    REJECTED = "rejected"
    """The planner's path failed the independent strict check and it had no other to offer (a
    geometric baseline returns one path)."""
    ERROR = "error"
    """The job raised."""
    UNPLANNED = "unplanned"
    """An assembly step with no connection path from its start pose: its frames are the reversed
    removal alone, and its parts count as placed."""


OK_STATUSES = (Status.SUCCESS, Status.ALREADY_FREE)
"""Removal step statuses whose parts are out."""
PLAN_OK_STATUSES = (Status.SUCCESS, Status.DISASSEMBLED)
"""Plan statuses that claim the product was taken apart (the checker holds them to it)."""
PLAN_STATUSES = (Status.SUCCESS, Status.DISASSEMBLED, Status.FAILURE, Status.TIMEOUT, Status.ERROR)
"""Every status a plan may end with (the schema's plan-level ``status``)."""
