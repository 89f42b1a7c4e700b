"""Generated datasets (paper §5 and App. B): random assemblies in the paper's layout, each with a
ground truth known by construction.

``generate_dataset(out, kind=..., count=..., seed=...)`` draws ``count`` assemblies of one kind
from the builders of ``asmwarp.fixtures`` with random parameters, and writes each as the paper's
data is laid out: a folder with one OBJ per part (file stem = part id) in its assembled pose,
normalised into the ``box_size`` cube and subdivided to edges of at most ``max_edge``
(``asmwarp.prepare.normalization`` and ``asmwarp.prepare.subdivide``, App. B.1 steps 7 and 9),
plus ``truth.json``. The kinds and their categories mirror the paper's:

- ``two-part`` (§6.2): ``peg`` (peg in a blind hole), ``keyed-peg``, ``washer`` (on a tilted
  shaft), ``slider`` (in an L-shaped channel), ``shells`` (nested cups), ``dovetail``; each with
  a random clearance and, as in Table 2's bottom row, a random global rotation.
- ``rotational`` (§6.2, App. B.2): ``screw`` (V threads with one or two starts, and lobed shafts,
  both twisted extrusions), ``puzzle`` (a twisted bar in a twisted slot, and a twist lock whose
  key turns before it comes out), ``others`` (a ring on a curved tube).
- ``multi-part`` (§6.3), by size class: ``small`` (3-9 parts: stacks, lidded boxes, pinned
  plates, bolted flanges), ``medium`` (10-49: peg boards, bolted flanges, lattices of
  cross-halved beams that come apart only layer by layer from the top) and ``large`` (50+: the
  same with more pegs, bolts and layers).

Item ``i`` of a kind goes to ``OUT/KIND/NNNNN_LABEL`` with ``NNNNN`` = ``i`` zero-padded to five
digits, and ``LABEL`` the category (two-part) or ``CATEGORY-FAMILY`` (``rotational/00001_puzzle-
twisted``, ``multi-part/00002_large-peg-board``). Categories take turns (item ``i`` is category
``i mod len(categories)``) and so do the families within a category, so any ``count`` is an even
mix and an item's name depends on its index alone.

Clearances are drawn as the gap wanted in the written item. Normalisation scales every gap, and
the facets of a twisted extrusion narrow a screw's, so an item is built again (at most
``CLEARANCE_ROUNDS`` times) with the builder clearance corrected until the gap as written, the
measured smallest distance between the parts of a two-part item, the designed one scaled for
more, is within ``CLEARANCE_TOLERANCE`` of the drawn one.

Item ``i`` draws its parameters from its own generator, ``numpy.random.default_rng`` of the
``SeedSequence(seed, spawn_key=(kind number, i))``, so it does not depend on ``count``, and the
same seed gives byte-identical files (OBJ coordinates are written with ``OBJ_DIGITS`` decimals).
An item is built in a hidden folder ``OUT/KIND/.NNNNN_LABEL.<random>.tmp``, checked, and renamed
into place with its ``truth.json`` written last: a folder that exists is complete. A re-run skips
complete items (it refuses one made with another seed or config) and removes the leftovers of an
interrupted one before building it again, so it resumes.

The checks, before the rename (a failure is a generator bug, ``DatasetError``): every part reads
back with ``asmwarp.assembly.load_assembly`` (watertight, finite, not degenerate) and is an
outward-wound volume, no edge is longer than ``max_edge``, every part lies in the cube, and no
two parts share volume deeper than ``max_overlap``, App. B.1's adaptive collision threshold at
zero initial penetration (``overlap_depth``, exact CSG intersection).

``truth.json`` (schema ``TRUTH_SCHEMA``)::

    {"schema": "asmwarp.dataset/1",
     "kind": "two-part" | "rotational" | "multi-part",
     "category": e.g. "peg", "screw", "small",
     "family": e.g. "peg", "thread", "peg-board",
     "generator": the asmwarp.fixtures builder, "params": its arguments (builder units),
     "seed": the dataset seed, "index": the item's index,
     "parts": part ids (sorted),
     "needs_rotation": true when no pure translation takes the first part of removal_order out,
     "rotation": the same flag under the key ../shared/data's truth.json files use,
     "removal_order": every part in a valid disassembly order, each removed while the later ones
                      are in place, the base (the part that stays) last; null where unknown,
     "base": the part that stays,
     "removable_first": parts that can come out of the whole assembly (both parts of a
                        two-part item: either can be the one that moves),
     "precedence": {part: parts that must be removed before it} for every part but the base,
     "directions": {part: unit vector [3], the (last) translation that removes it},
     "travel": {part: length of that translation [unit]},
     "removal": the known motion of the first part of removal_order: {"part", "direction",
                "needs_rotation", "min_actions", "travel", "path": [{"translate": [3]} |
                {"screw": {"axis", "point", "angle" [rad], "translation" [unit]}}]}
                (asmwarp.fixtures.apply_path_pose applies it),
     "clearance": the gap between mating surfaces as written [unit]: measured (the smallest
                  distance between the parts) for two parts, the designed gap for more,
     "transform": {"rotation": 3x3, "scale": s, "translation": [3]}: file coordinates are
                  scale * rotation @ x + translation of the builder's x,
     "config": the DatasetConfig, as a dict}

Vectors and lengths are in the written files' frame and units. Every category's ground truth
comes from its builder's ``meta`` (see ``asmwarp.fixtures``).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import shutil
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from trimesh.collision import CollisionManager

from asmwarp import fixtures as fx
from asmwarp.assembly import Assembly, InputError
from asmwarp.config import config_to_dict
from asmwarp.dataset_recipes import DatasetConfig, Recipe, recipe_for
from asmwarp.dataset_verify import TRUTH_FILE, TRUTH_SCHEMA, check_truth, read_truth, verify_item
from asmwarp.io import atomic_write_json
from asmwarp.prepare import normalization, subdivide

OBJ_DIGITS = 8
"""Decimals of the OBJ coordinates [-]: 1e-8 unit, far below any clearance, and a fixed format
so that files are byte-identical across runs."""
INDEX_DIGITS = 5
"""Digits of an item's index in its folder name [-]."""
KINDS = ("two-part", "rotational", "multi-part")
"""Kinds of dataset, in the order that numbers them for seeding."""
TEMP_SUFFIX = ".tmp"
"""Suffix of the hidden folder an item is built in."""
CLEARANCE_TOLERANCE = 0.05
"""An item is built again when its written gap misses the drawn one by more than this fraction [-]."""
CLEARANCE_ROUNDS = 2
"""Most rebuilds of an item to correct its gap [-]."""


def item_name(kind: str, index: int) -> str:
    """The folder name of item ``index`` of ``kind``, e.g. ``00000_peg``."""
    return f"{index:0{INDEX_DIGITS}d}_{recipe_for(kind, index).label}"


def _part_range(kind: str, category: str, config: DatasetConfig) -> tuple[int, int]:
    if kind != "multi-part":
        return (2, 2)
    return {"small": config.small_parts, "medium": config.medium_parts, "large": config.large_parts}[category]



# ----------------------------------------------------------------------------------------------
# one item
# ----------------------------------------------------------------------------------------------


@dataclass
class Item:
    """A generated assembly before it is written: parts in the file frame and the ground truth."""

    name: str
    meshes: dict[str, trimesh.Trimesh]
    truth: dict


def build_item(kind: str, index: int, seed: int, config: DatasetConfig = DatasetConfig()) -> Item:
    """Build item ``index`` of ``kind`` for ``seed`` in memory (no checks; ``generate_dataset``
    checks and writes).

    Args:
        kind: one of ``KINDS``.
        index: the item's index (>= 0) [-].
        seed: the dataset seed.
        config: parameter ranges and pre-processing.
    """
    recipe = recipe_for(kind, index)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(KINDS.index(kind), index)))
    params = recipe.draw(rng, config, _part_range(kind, recipe.category, config))
    rotate = {"two-part": config.rotate_two_part, "rotational": config.rotate_rotational,
              "multi-part": config.rotate_multi_part}[kind]
    rotation = fx.random_rotation(rng) if rotate else np.eye(3)
    wanted = params["clearance"]
    params["clearance"] = min(wanted, recipe.cap(params))
    asm, meshes, scale, translation = _built(recipe, params, rotation, config)
    gap = _gap(asm, params, scale)
    # normalisation scales the gap, and a twisted thread's facets narrow it: build again with
    # the builder clearance that gives the gap wanted
    for _ in range(CLEARANCE_ROUNDS):
        corrected = min(params["clearance"] * wanted / gap, recipe.cap(params))
        if abs(corrected / params["clearance"] - 1.0) <= CLEARANCE_TOLERANCE:
            break
        params["clearance"] = corrected
        asm, meshes, scale, translation = _built(recipe, params, rotation, config)
        gap = _gap(asm, params, scale)
    truth = _truth(kind, recipe, index, seed, config, asm, params, rotation, scale, translation, gap)
    return Item(name=item_name(kind, index), meshes=meshes, truth=truth)


def min_gap(a: trimesh.Trimesh, b: trimesh.Trimesh) -> float:
    """The smallest distance between the surfaces of two parts (python-fcl, exact on the
    triangles) [unit]; 0 when they touch or cross."""
    manager = CollisionManager()
    manager.add_object("a", a)
    return max(float(manager.min_distance_single(b)), 0.0)


def _gap(asm: Assembly, params: dict, scale: float) -> float:
    """The gap between mating surfaces as written [unit]: for two parts measured (on the
    builder's meshes, which normalisation only rotates and scales; a twisted extrusion's facets
    leave it short of the designed gap), else the designed gap (prisms in prismatic holes), both
    times the normalisation's ``scale``."""
    if len(asm.parts) == 2:
        return scale * min_gap(*asm.meshes)
    return scale * params["clearance"]


def _built(recipe: Recipe, params: dict, rotation: np.ndarray, config: DatasetConfig):
    """(assembly, meshes in the file frame, scale, translation) of one build of ``recipe``."""
    asm = recipe.builder(**params)
    turn = np.eye(4)
    turn[:3, :3] = rotation
    meshes = {}
    for part in asm.parts:  # builders centre the assembly on the origin
        mesh = part.mesh.copy()
        mesh.apply_transform(turn)
        meshes[part.id] = mesh
    scale, translation = normalization(meshes.values(), config.box_size)
    place = np.diag([scale, scale, scale, 1.0])
    place[:3, 3] = translation
    for pid, mesh in meshes.items():
        mesh.apply_transform(place)
        meshes[pid] = subdivide(mesh, config.max_edge)
    return asm, meshes, scale, translation


def _last_travel(removal: dict) -> float:
    """Length of the last segment of a removal path, the translation that frees the part [unit]."""
    last = removal["path"][-1]
    if "translate" in last:
        return float(np.linalg.norm(last["translate"]))
    return float(last["screw"]["translation"])


def _truth(kind, recipe, index, seed, config, asm, params, rotation, scale, translation, gap) -> dict:
    """``truth.json`` of an item from its builder's ``meta``, mapped into the file frame."""

    def vec(v) -> list[float]:
        return (rotation @ np.asarray(v, dtype=float)).tolist()

    def point(v) -> list[float]:
        return (scale * (rotation @ np.asarray(v, dtype=float)) + translation).tolist()

    removal = asm.meta["removal"]
    path = []
    for seg in removal["path"]:
        if "translate" in seg:
            path.append({"translate": (scale * np.asarray(vec(seg["translate"]))).tolist()})
        else:
            s = seg["screw"]
            path.append({"screw": {"axis": vec(s["axis"]), "point": point(s["point"]), "angle": float(s["angle"]),
                                   "translation": scale * float(s["translation"])}})
    parts = sorted(asm.part_ids)
    if "sequence" in asm.meta:
        seq = asm.meta["sequence"]
        order, base, precedence = list(seq["order"]), seq["base"], seq["precedence"]
        directions = {p: vec(d) for p, d in seq["directions"].items()}
        travel = {p: scale * t for p, t in seq["travel"].items()}
        removable = [p for p in order[:-1] if not precedence[p]]
    else:
        moving = removal["part"]
        base = next(p for p in parts if p != moving)
        order, precedence = [moving, base], {moving: []}
        directions, travel = {moving: vec(removal["direction"])}, {moving: scale * _last_travel(removal)}
        removable = parts  # either part can be the one that moves
    return {
        "schema": TRUTH_SCHEMA,
        "kind": kind,
        "category": recipe.category,
        "family": recipe.family,
        "generator": asm.meta["generator"],
        "params": params,
        "seed": seed,
        "index": index,
        "parts": parts,
        "needs_rotation": bool(removal["needs_rotation"]),
        "rotation": bool(removal["needs_rotation"]),
        "removal_order": order,
        "base": base,
        "removable_first": removable,
        "precedence": {p: list(v) for p, v in precedence.items()},
        "directions": directions,
        "travel": travel,
        "removal": {"part": removal["part"], "direction": vec(removal["direction"]),
                    "needs_rotation": bool(removal["needs_rotation"]), "min_actions": int(removal["min_actions"]),
                    "travel": scale * _last_travel(removal), "path": path},
        "clearance": gap,
        "transform": {"rotation": rotation.tolist(), "scale": scale, "translation": translation.tolist()},
        "config": _config_json(config),
    }


def _config_json(config: DatasetConfig) -> dict:
    """The config as truth.json holds it (tuples as lists), for comparisons on resume."""
    return json.loads(json.dumps(config_to_dict(config)))


def obj_bytes(mesh: trimesh.Trimesh) -> bytes:
    """A mesh as OBJ text (vertices, then 1-based triangles), coordinates with ``OBJ_DIGITS``
    decimals: the same mesh always gives the same bytes."""
    out = io.StringIO()
    coordinate = f"%.{OBJ_DIGITS}f"
    # + 0.0 turns negative zeros into zeros
    np.savetxt(out, np.asarray(mesh.vertices, dtype=np.float64) + 0.0, fmt=f"v {coordinate} {coordinate} {coordinate}")
    np.savetxt(out, np.asarray(mesh.faces, dtype=np.int64) + 1, fmt="f %d %d %d")
    return out.getvalue().encode()



def _existing(folder: Path, kind: str, index: int, seed: int, config: DatasetConfig) -> None:
    """Accept a complete item made with the same settings; raise InputError otherwise."""
    truth = read_truth(folder)
    if truth is None:
        raise InputError(folder, f"exists but has no {TRUTH_FILE}, so it is not a dataset item (remove it)")
    expected = {"schema": TRUTH_SCHEMA, "kind": kind, "index": index, "seed": seed, "config": _config_json(config)}
    differ = [key for key, value in expected.items() if truth.get(key) != value]
    if differ:
        raise InputError(folder, f"was generated with another {', '.join(differ)}; write to another folder or remove it")
    try:
        check_truth(truth)
    except ValueError as exc:
        raise InputError(folder / TRUTH_FILE, f"is not a consistent dataset truth ({exc}); remove the item") from exc


def write_item(item: Item, kind_dir: Path, config: DatasetConfig = DatasetConfig()) -> dict:
    """Write, check and move ``item`` into ``kind_dir / item.name`` through a hidden temporary
    folder; returns ``verify_item``'s summary. Raises DatasetError (nothing is left behind)."""
    staging = kind_dir / f".{item.name}.{uuid.uuid4().hex}{TEMP_SUFFIX}"
    staging.mkdir(parents=True)
    try:
        for pid, mesh in item.meshes.items():
            (staging / f"{pid}.obj").write_bytes(obj_bytes(mesh))
        summary = verify_item(staging, config)
        atomic_write_json(staging / TRUTH_FILE, item.truth)  # last: its presence marks a complete item
        os.rename(staging, kind_dir / item.name)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return summary


def generate_dataset(out: str | os.PathLike, *, kind: str, count: int, seed: int,
                     config: DatasetConfig = DatasetConfig(),
                     log: Callable[[str], None] | None = None) -> list[Path]:
    """Generate (or resume) ``count`` items of ``kind`` under ``out / kind``.

    Args:
        out: dataset folder; created if missing.
        kind: one of ``KINDS``.
        count: number of items [-] (>= 1); items ``0 .. count - 1``.
        seed: dataset seed: the same seed and config give byte-identical items.
        config: parameter ranges and pre-processing.
        log: called with one line per item (written or kept), e.g. ``print``.

    Returns:
        The item folders, in index order.

    Raises:
        ValueError: unknown ``kind`` or ``count`` < 1.
        InputError: an item folder exists that this call did not make (another seed or config,
            or no truth.json).
        DatasetError: a generated item failed its checks.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown kind {kind!r} (known: {', '.join(KINDS)})")
    if int(count) != count or count < 1:
        raise ValueError("count must be an integer >= 1")
    kind_dir = Path(out) / kind
    kind_dir.mkdir(parents=True, exist_ok=True)
    folders = []
    for index in range(int(count)):
        name = item_name(kind, index)
        folder = kind_dir / name
        if folder.exists():
            _existing(folder, kind, index, seed, config)
            if log:
                log(f"{kind}/{name}: complete, kept")
        else:
            for stale in kind_dir.glob(f".{name}.*{TEMP_SUFFIX}"):  # an interrupted run's leftovers
                shutil.rmtree(stale, ignore_errors=True)
            t0 = time.perf_counter()
            summary = write_item(build_item(kind, index, seed, config), kind_dir, config)
            if log:
                log(f"{kind}/{name}: {summary['parts']} parts, {summary['faces']} triangles, "
                    f"{time.perf_counter() - t0:.2f} s")
        folders.append(folder)
    return folders


# ----------------------------------------------------------------------------------------------
# command line
# ----------------------------------------------------------------------------------------------


DATASET_EPILOG = """layout: OUT/KIND/NNNNN_LABEL/ with one OBJ per part (file stem = part id) and truth.json
(schema asmwarp.dataset/1, see the asmwarp.dataset docstring); lengths in the 10-unit cube.
Re-running the same command resumes: complete items are kept.
examples:
  asmwarp dataset generate data/ --kind two-part --count 120 --seed 0
  asmwarp dataset generate data/ --kind multi-part --count 30 --seed 0
"""


def add_dataset_cli(subparsers) -> None:
    """Add ``dataset generate`` to an argparse ``subparsers`` object (``asmwarp`` wires it)."""
    parser = subparsers.add_parser("dataset", help="generated assemblies with known ground truth (paper §5 layout)")
    sub = parser.add_subparsers(dest="dataset_command", required=True)
    p = sub.add_parser("generate", help="write random assemblies of one kind, each with truth.json",
                       epilog=DATASET_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("out", help="dataset folder; items go to OUT/KIND/NNNNN_LABEL")
    p.add_argument("--kind", required=True, choices=KINDS, help="two-part, rotational or multi-part")
    p.add_argument("--count", required=True, type=int, help="number of items [-]")
    p.add_argument("--seed", type=int, default=0, help="dataset seed (default 0)")
    p.set_defaults(func=cmd_dataset_generate)


def cmd_dataset_generate(args) -> int:
    """``asmwarp dataset generate``: exit 0 when every item is complete; bad input raises InputError."""
    if args.count < 1:
        raise InputError("--count", f"must be at least 1, got {args.count}")
    t0 = time.perf_counter()
    folders = generate_dataset(args.out, kind=args.kind, count=args.count, seed=args.seed, log=print)
    print(f"{len(folders)} {args.kind} item(s) in {Path(args.out) / args.kind}, {time.perf_counter() - t0:.1f} s")
    return 0
