"""The independent check of a gravity-aware plan's stability (``asmwarp.gravity_sequence``).

Every step's ``stability`` claims that while the step's part moves, the parts around it stand on
the ground in the step's ground pose with the step's held parts (and the base) held. The check
simulates each such stand again, built from the assembly and the checker's own configuration (a
``SimConfig``, an ``SdfConfig`` and a ``GravityConfig`` of defaults unless the caller gives
others), at ``GravityConfig.check_dt``, finer than the planner's step, by ASAP's rule alone (the planner
also requires each stand to settle, ``GravityConfig.settle_to_plan``). From the plan it takes
only what the plan decided: which parts are present (from its steps), which are held, the base
and the ground pose's rotation; it recomputes the ground's height, every displacement, and the
grippers each step needs against the checker's ``max_grippers``.

Unlike the geometric check (``asmwarp.check``), this is a simulation: it shares the simulator's
contact model, because standing is a question of dynamics, not of geometry.
"""

from __future__ import annotations

from asmwarp.assembly import Assembly
from asmwarp.config import GravityConfig, SdfConfig, SimConfig
from asmwarp.plan import parse_matrix
from asmwarp.simulation import Scene
from asmwarp.stability import Stand, Stander


def _claims(plan: dict, universe: list[str], problems: list[str]) -> list[tuple[str, set[str], dict]]:
    """(label, parts standing, stability record) of every step that carries one, and the
    finished product's; a step of a successful plan without one is a problem."""
    removed: list[str] = []
    out = []
    for k, step in enumerate(plan.get("disassembly") or []):
        removed += list(step.get("parts", []))
        out.append((f"disassembly step {k} [{', '.join(step.get('parts', []))}]",
                    {p for p in universe if p not in removed}, step.get("stability")))
    placed = {p for p in universe if p not in removed}
    for k, step in enumerate(plan.get("assembly_steps") or []):
        out.append((f"assembly step {k} [{', '.join(step.get('parts', []))}]", set(placed), step.get("stability")))
        placed |= set(step.get("parts", []))
    out.append(("the finished product", set(universe), (plan.get("gravity") or {}).get("final")))
    for label, _, record in out:
        if not isinstance(record, dict):
            problems.append(f"{label}: no stability record")
    return [c for c in out if isinstance(c[2], dict)]


def check_stability(plan: dict, assembly: Assembly, gravity: GravityConfig = GravityConfig(),
                    sim: SimConfig = SimConfig(), sdf: SdfConfig = SdfConfig(), *,
                    device: str | None = None) -> list[str]:
    """The problems of a gravity-aware plan's stability claims (empty when every stand holds):
    a step whose parts fall when simulated again, one that needs more grippers than
    ``gravity.max_grippers``, a malformed record, and a plan whose ``max_grippers`` is not the
    largest any step needs."""
    problems: list[str] = []
    scene = Scene.build(assembly, sim=sim, sdf=sdf, device=device)
    ids = scene.part_ids
    index = {p: i for i, p in enumerate(ids)}
    base = (plan.get("gravity") or {}).get("base_part")
    if base is not None and base not in index:
        return [f"gravity.base_part {base!r} is not a part of the assembly"]
    stands, labels, grippers = [], [], []
    for label, present, record in _claims(plan, ids, problems):
        held = [p for p in record.get("held", []) if p != base]
        unknown = [p for p in held if p not in index] + [p for p in held if p not in present]
        matrix, why = parse_matrix(record.get("ground_pose"))
        if matrix is None:
            problems.append(f"{label}: ground_pose {why}")
            continue
        pose = matrix[:3, :3]
        if unknown:
            problems.append(f"{label}: held parts {', '.join(unknown)} are not among the parts standing")
            continue
        moving = label != "the finished product"
        need = len(held) + int(moving)
        if need > gravity.max_grippers:
            problems.append(f"{label}: needs {need} grippers, more than the {gravity.max_grippers} available")
        if moving:
            grippers.append(need)
        fixed = held + ([base] if base is not None and base in present else [])
        stands.append(Stand(tuple(sorted(index[p] for p in present)), tuple(sorted(index[p] for p in fixed)), pose))
        labels.append(label)
    judge = Stander(scene, gravity, judge=True)
    for label, standing in zip(labels, judge.settle(stands, dt=gravity.check_dt), strict=True):
        if not standing.stable:
            moved = ", ".join(f"{ids[i]} {standing.moved[i] / scene.scale:.3g}" for i in standing.fallen)
            problems.append(f"{label}: does not stand when simulated again at dt {gravity.check_dt} s: {moved} "
                            f"(fallen, moved in input units)")
    claimed = plan.get("max_grippers")
    if grippers and claimed != max(grippers):
        problems.append(f"max_grippers is {claimed!r}, but the steps need {max(grippers)}")
    return problems


__all__ = ["check_stability"]
