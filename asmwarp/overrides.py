"""``--set SECTION.FIELD=VALUE``: copies of the frozen configs with fields set from strings
(``asmwarp plan``, ``plan-path``, ``simulate`` and ``bench``)."""

from __future__ import annotations

import dataclasses
from typing import Any, Sequence

from asmwarp.config import PlanConfig, SequenceConfig
from asmwarp.status import StrEnum


def apply_overrides(items: Sequence[str], plan: PlanConfig,
                    seq: SequenceConfig | None = None) -> tuple[PlanConfig, SequenceConfig | None]:
    """Copies of ``plan`` and ``seq`` with fields set from ``SECTION.FIELD=VALUE`` strings
    (``sim.dead_zone_fraction=0``), SECTION one of sim, sdf, search, and sequence where ``seq``
    is given. A value is read as the field's default is typed (a number, a bool as true/false, a
    string), and 'none' sets an optional field to None. Raises ValueError naming the item for an
    unknown section or field or a bad value."""
    configs: dict[str, Any] = {"sim": plan.sim, "sdf": plan.sdf, "search": plan.search}
    if seq is not None:
        configs["sequence"] = seq
    changes: dict[str, dict[str, Any]] = {}
    for item in items:
        key, sep, text = item.partition("=")
        section, dot, name = key.strip().partition(".")
        if not sep or not dot:
            raise ValueError(f"{item!r} is not SECTION.FIELD=VALUE (for example sim.dead_zone_fraction=0)")
        if section not in configs:
            raise ValueError(f"{item!r}: no section {section!r} (have {', '.join(configs)})")
        current = configs[section]
        fields = {f.name: f for f in dataclasses.fields(current)}
        if name not in fields:
            raise ValueError(f"{item!r}: {type(current).__name__} has no field {name!r}")
        changes.setdefault(section, {})[name] = _parse_value(item, text.strip(), getattr(current, name),
                                                             fields[name].type)
    new = {section: dataclasses.replace(configs[section], **values) for section, values in changes.items()}
    seq = new.pop("sequence", seq)
    return dataclasses.replace(plan, **new), seq


def _parse_value(item: str, text: str, default: Any, annotation: str) -> Any:
    """``text`` as a value of a field whose default is ``default`` (annotation as written)."""
    if text.lower() == "none":
        if default is None or "None" in str(annotation):
            return None
        raise ValueError(f"{item!r}: the field is not optional")
    kind = str if isinstance(default, StrEnum) else type(default)  # a named choice: its config says which
    if default is None:  # an optional number: int | None or float | None
        kind = int if str(annotation).startswith("int") else float
    try:
        if kind is bool:
            if text.lower() not in ("true", "false"):
                raise ValueError(text)
            return text.lower() == "true"
        return kind(float(text)) if kind is int and float(text).is_integer() else kind(text)
    except ValueError:
        raise ValueError(f"{item!r}: {text!r} is not a {kind.__name__}") from None


__all__ = ["apply_overrides"]
