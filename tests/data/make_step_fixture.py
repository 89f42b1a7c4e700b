"""Write the STEP test fixtures (ISO 10303-21, AP214) from plain Python: no CAD kernel needed.

``cascadio`` (OpenCASCADE) only reads STEP, and a CAD kernel that writes it (OCP, cadquery) is a
large install for one small file, so this script writes the exchange text itself. Solids are
polyhedra: every face is planar (``PLANE``), every edge a straight ``LINE``, each face given by
its outer loop and optional hole loops, so ``MANIFOLD_SOLID_BREP`` needs no curved geometry.
Products and their placements follow the AP214 assembly structure: ``NEXT_ASSEMBLY_USAGE_OCCURRENCE``
with a ``CONTEXT_DEPENDENT_SHAPE_REPRESENTATION`` carrying an ``ITEM_DEFINED_TRANSFORMATION``.

``python tests/data/make_step_fixture.py`` regenerates ``tests/data/bolts.step``: a base block
and a cover plate with three through holes, and three instances of one ``bolt`` product in a
``bolt_set`` sub-assembly, each bolt turned about its axis by a different angle. Lengths are in
millimetres. The tests also call ``step_text`` to write variants (other units, empty products).
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
FIXTURE = HERE / "bolts.step"
"""The committed fixture."""

SEGMENTS = 12
"""Sides of the polygons standing in for round shanks and holes [-]."""
KEY = 9
"""Decimals to which coordinates are rounded when vertices are shared between faces [-]."""

# --------------------------------------------------------------------------------------------
# the fixture's geometry [mm]: bolts stand in through holes of the cover and the base

BLOCK_HALF = (40.0, 15.0)
"""Half length and half width of the base and the cover [mm]."""
BASE_Z = (-12.0, 0.0)
"""Bottom and top of the base [mm]."""
GAP = 0.5
"""Gap between the base and the cover, and between the cover and each bolt head [mm]."""
COVER_THICKNESS = 6.0
"""[mm]"""
HOLE_X = (-25.0, 0.0, 25.0)
"""x of the hole centres, at y = 0 [mm]."""
HOLE_RADIUS = 3.6
"""Circumradius of the 12-sided holes [mm]."""
SHANK_RADIUS = 3.0
"""Circumradius of the 12-sided bolt shank [mm]."""
SHANK_LENGTH = 16.0
"""[mm]"""
HEAD_RADIUS = 5.5
"""Circumradius of the hexagonal head [mm]."""
HEAD_HEIGHT = 4.0
"""[mm]"""
BOLT_TURNS_DEG = (0.0, 20.0, 40.0)
"""Each bolt instance's turn about its axis [deg]: the placements are not mere translations."""


# --------------------------------------------------------------------------------------------
# polyhedra


@dataclass
class Polyhedron:
    """A closed polyhedral solid: planar faces, each a list of loops of vertex positions.

    The first loop of a face is its outer bound, counter-clockwise seen from outside the solid;
    further loops are holes, clockwise seen from outside.
    """

    faces: list[list[np.ndarray]] = field(default_factory=list)

    def add(self, *loops) -> None:
        self.faces.append([np.asarray(loop, np.float64) for loop in loops])


def polygon(radius: float, sides: int, centre=(0.0, 0.0), phase: float = 0.0) -> np.ndarray:
    """(sides, 2) counter-clockwise regular polygon with its first vertex at angle ``phase`` [rad]."""
    a = phase + 2.0 * math.pi * np.arange(sides) / sides
    return np.column_stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)])


def _at(poly: np.ndarray, z: float) -> np.ndarray:
    return np.column_stack([poly, np.full(len(poly), z)])


def _walls(solid: Polyhedron, poly: np.ndarray, z0: float, z1: float, outward: bool) -> None:
    """Side quads of the prism over ``poly`` (counter-clockwise) from z0 to z1; ``outward``: the
    solid is inside the polygon (else the polygon is a hole and the walls face its axis)."""
    n = len(poly)
    for k in range(n):
        a, b = poly[k], poly[(k + 1) % n]
        quad = [(*a, z0), (*b, z0), (*b, z1), (*a, z1)]
        solid.add(quad if outward else quad[::-1])


def prism(outer: np.ndarray, z0: float, z1: float, holes: tuple[np.ndarray, ...] = ()) -> Polyhedron:
    """The prism over the counter-clockwise polygon ``outer`` from z0 to z1 with through holes."""
    solid = Polyhedron()
    solid.add(_at(outer, z1), *[_at(h[::-1], z1) for h in holes])
    solid.add(_at(outer[::-1], z0), *[_at(h, z0) for h in holes])
    _walls(solid, outer, z0, z1, outward=True)
    for h in holes:
        _walls(solid, h, z0, z1, outward=False)
    return solid


def bolt(shank: np.ndarray, head: np.ndarray, shank_length: float, head_height: float) -> Polyhedron:
    """A head over ``head`` on z in [0, head_height] and a shank over ``shank`` below it down to
    -shank_length (both polygons counter-clockwise, the shank inside the head)."""
    solid = Polyhedron()
    solid.add(_at(head, head_height))
    solid.add(_at(head[::-1], 0.0), _at(shank, 0.0))
    solid.add(_at(shank[::-1], -shank_length))
    _walls(solid, head, 0.0, head_height, outward=True)
    _walls(solid, shank, -shank_length, 0.0, outward=True)
    return solid


# --------------------------------------------------------------------------------------------
# products


@dataclass
class Product:
    """A STEP product: a part (``solids``) or an assembly (``children``: (product, 4x4 placement))."""

    name: str
    solids: list[Polyhedron] = field(default_factory=list)
    children: list[tuple[Product, np.ndarray]] = field(default_factory=list)


def placement(translation=(0.0, 0.0, 0.0), turn_deg: float = 0.0) -> np.ndarray:
    """(4, 4) rotation by ``turn_deg`` about z, then the translation [file units]."""
    c, s = math.cos(math.radians(turn_deg)), math.sin(math.radians(turn_deg))
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:3, 3] = translation
    return m


def _real(v: float) -> str:
    """A STEP REAL: always with a decimal point."""
    text = f"{float(v):.9f}".rstrip("0")
    return "0." if text in ("0.", "-0.") else text


METERS_PER_UNIT = {"mm": 1e-3, "m": 1.0, "inch": 0.0254}
"""The length units ``step_text`` can write, with their size [m]."""


class _Writer:
    """Numbers entities and keeps their text in order; equal points and directions are written
    once (it keeps the committed fixture small)."""

    def __init__(self):
        self.lines: list[str] = []
        self.shared: dict[str, str] = {}

    def add(self, text: str) -> str:
        self.lines.append(text)
        return f"#{len(self.lines)}"

    def add_shared(self, text: str) -> str:
        if text not in self.shared:
            self.shared[text] = self.add(text)
        return self.shared[text]

    def point(self, p) -> str:
        return self.add_shared(f"CARTESIAN_POINT('',({','.join(_real(v) for v in p)}))")

    def direction(self, d) -> str:
        d = np.asarray(d, np.float64)
        return self.add_shared(f"DIRECTION('',({','.join(_real(v) for v in d / np.linalg.norm(d))}))")

    def axis(self, matrix: np.ndarray) -> str:
        return self.add(f"AXIS2_PLACEMENT_3D('',{self.point(matrix[:3, 3])},{self.direction(matrix[:3, 2])},"
                        f"{self.direction(matrix[:3, 0])})")


def _solid(w: _Writer, solid: Polyhedron, name: str) -> str:
    """A MANIFOLD_SOLID_BREP of ``solid``: shared vertices and edges, one PLANE per face."""
    vertices: dict[tuple, str] = {}
    edges: dict[tuple, str] = {}

    def vertex(p) -> tuple:
        key = tuple(np.round(p, KEY) + 0.0)
        if key not in vertices:
            vertices[key] = w.add(f"VERTEX_POINT('',{w.point(p)})")
        return key

    def oriented(a, b) -> str:
        ka, kb = vertex(a), vertex(b)
        if (kb, ka) in edges:
            return w.add(f"ORIENTED_EDGE('',*,*,{edges[(kb, ka)]},.F.)")
        if (ka, kb) in edges:
            raise ValueError(f"edge {ka} -> {kb} is used twice in the same direction: the solid is not closed")
        vector = w.add_shared(f"VECTOR('',{w.direction(b - a)},1.)")
        line = w.add(f"LINE('',{w.point(a)},{vector})")
        edges[(ka, kb)] = w.add(f"EDGE_CURVE('',{vertices[ka]},{vertices[kb]},{line},.T.)")
        return w.add(f"ORIENTED_EDGE('',*,*,{edges[(ka, kb)]},.T.)")

    faces = []
    for loops in solid.faces:
        outer = loops[0]
        # Newell's normal of the outer loop: the face's outward normal
        normal = np.sum(np.cross(outer, np.roll(outer, -1, axis=0)), axis=0)
        x_dir = outer[1] - outer[0]
        frame = np.eye(4)
        frame[:3, 0], frame[:3, 2], frame[:3, 3] = x_dir, normal, outer[0]
        plane = w.add(f"PLANE('',{w.axis(frame)})")
        bounds = []
        for k, loop in enumerate(loops):
            edge_ids = [oriented(loop[i], loop[(i + 1) % len(loop)]) for i in range(len(loop))]
            edge_loop = w.add(f"EDGE_LOOP('',({','.join(edge_ids)}))")
            bounds.append(w.add(f"{'FACE_OUTER_BOUND' if k == 0 else 'FACE_BOUND'}('',{edge_loop},.T.)"))
        faces.append(w.add(f"ADVANCED_FACE('',({','.join(bounds)}),{plane},.T.)"))
    shell = w.add(f"CLOSED_SHELL('',({','.join(faces)}))")
    return w.add(f"MANIFOLD_SOLID_BREP('{name}',{shell})")


def _length_unit(w: _Writer, units: str) -> str:
    """The unit entity of ``units`` (a key of ``METERS_PER_UNIT``): an SI unit, or the inch as
    a conversion-based unit of 25.4 mm (as CAD systems write it)."""
    if units == "inch":
        mm = w.add("( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT(.MILLI.,.METRE.) )")
        measure = w.add(f"LENGTH_MEASURE_WITH_UNIT(LENGTH_MEASURE({_real(METERS_PER_UNIT['inch'] / 1e-3)}),{mm})")
        dims = w.add("DIMENSIONAL_EXPONENTS(1.,0.,0.,0.,0.,0.,0.)")
        return w.add(f"( CONVERSION_BASED_UNIT('INCH',{measure}) LENGTH_UNIT() NAMED_UNIT({dims}) )")
    prefix = {"mm": ".MILLI.", "m": "$"}[units]
    return w.add(f"( LENGTH_UNIT() NAMED_UNIT(*) SI_UNIT({prefix},.METRE.) )")


def step_text(root: Product, *, units: str = "mm", scale: float = 1.0, file_name: str = "fixture.step") -> str:
    """The STEP AP214 text of the product tree under ``root``.

    Args:
        root: the top product.
        units: the file's length unit, a key of ``METERS_PER_UNIT``.
        scale: factor applied to every coordinate and placement translation as written [-]
            (to write the same geometry in another unit).
        file_name: the name in the header.
    """
    w = _Writer()
    app = w.add("APPLICATION_CONTEXT('core data for automotive mechanical design processes')")
    w.add(f"APPLICATION_PROTOCOL_DEFINITION('international standard','automotive_design',2000,{app})")
    product_context = w.add(f"PRODUCT_CONTEXT('',{app},'mechanical')")
    definition_context = w.add(f"PRODUCT_DEFINITION_CONTEXT('part definition',{app},'design')")
    length = _length_unit(w, units)
    angle = w.add("( NAMED_UNIT(*) PLANE_ANGLE_UNIT() SI_UNIT($,.RADIAN.) )")
    solid_angle = w.add("( NAMED_UNIT(*) SI_UNIT($,.STERADIAN.) SOLID_ANGLE_UNIT() )")
    uncertainty = w.add(f"UNCERTAINTY_MEASURE_WITH_UNIT(LENGTH_MEASURE(1.E-07),{length},'distance_accuracy_value',"
                        "'confusion accuracy')")
    context = w.add(f"( GEOMETRIC_REPRESENTATION_CONTEXT(3) GLOBAL_UNCERTAINTY_ASSIGNED_CONTEXT(({uncertainty})) "
                    f"GLOBAL_UNIT_ASSIGNED_CONTEXT(({length},{angle},{solid_angle})) "
                    "REPRESENTATION_CONTEXT('Context #1','3D Context with UNIT and UNCERTAINTY') )")

    written: dict[int, tuple[str, str, str]] = {}
    usage = [0]

    def scaled(m: np.ndarray) -> np.ndarray:
        m = m.copy()
        m[:3, 3] *= scale
        return m

    def emit(product: Product) -> tuple[str, str, str]:
        """(product definition, its shape representation, the representation's origin axis)."""
        if id(product) in written:
            return written[id(product)]
        children = [(child, emit(child), pose) for child, pose in product.children]
        p = w.add(f"PRODUCT('{product.name}','{product.name}','',({product_context}))")
        w.add(f"PRODUCT_RELATED_PRODUCT_CATEGORY('part',$,({p}))")
        formation = w.add(f"PRODUCT_DEFINITION_FORMATION('','',{p})")
        definition = w.add(f"PRODUCT_DEFINITION('design','',{formation},{definition_context})")
        shape = w.add(f"PRODUCT_DEFINITION_SHAPE('','',{definition})")
        origin = w.axis(np.eye(4))
        items = [origin]
        for k, solid in enumerate(product.solids):
            mesh = Polyhedron([[scale * loop for loop in face] for face in solid.faces])
            items.append(_solid(w, mesh, f"{product.name}_solid{k + 1}"))
        placements = [w.axis(scaled(pose)) for _, _, pose in children]
        kind = "ADVANCED_BREP_SHAPE_REPRESENTATION" if product.solids else "SHAPE_REPRESENTATION"
        rep = w.add(f"{kind}('',({','.join(items + placements)}),{context})")
        w.add(f"SHAPE_DEFINITION_REPRESENTATION({shape},{rep})")
        seen: dict[str, int] = {}
        for (child, (child_def, child_rep, child_origin), _), target in zip(children, placements):
            usage[0] += 1
            # instance names as CAD systems write them: the product's name and a count
            seen[child.name] = seen.get(child.name, 0) + 1
            instance = f"{child.name}:{seen[child.name]}"
            transform = w.add(f"ITEM_DEFINED_TRANSFORMATION('','',{child_origin},{target})")
            relation = w.add(f"( REPRESENTATION_RELATIONSHIP('','',{child_rep},{rep}) "
                             f"REPRESENTATION_RELATIONSHIP_WITH_TRANSFORMATION({transform}) "
                             "SHAPE_REPRESENTATION_RELATIONSHIP() )")
            nauo = w.add(f"NEXT_ASSEMBLY_USAGE_OCCURRENCE('{usage[0]}','{instance}','',{definition},{child_def},$)")
            occurrence = w.add(f"PRODUCT_DEFINITION_SHAPE('Placement','Placement of an item',{nauo})")
            w.add(f"CONTEXT_DEPENDENT_SHAPE_REPRESENTATION({relation},{occurrence})")
        written[id(product)] = (definition, rep, origin)
        return written[id(product)]

    emit(root)
    header = [
        "ISO-10303-21;",
        "HEADER;",
        "FILE_DESCRIPTION(('asmwarp test fixture'),'2;1');",
        f"FILE_NAME('{file_name}','2024-01-01T00:00:00',(''),(''),'tests/data/make_step_fixture.py','asmwarp','');",
        "FILE_SCHEMA(('AUTOMOTIVE_DESIGN { 1 0 10303 214 1 1 1 1 }'));",
        "ENDSEC;",
        "DATA;",
    ]
    body = [f"#{k}={text};" for k, text in enumerate(w.lines, start=1)]
    return "\n".join(header + body + ["ENDSEC;", "END-ISO-10303-21;", ""])


def bolted_joint() -> Product:
    """The fixture's product tree: joint -> base, cover, bolt_set -> 3 x bolt [mm]."""
    outline = np.array([[-BLOCK_HALF[0], -BLOCK_HALF[1]], [BLOCK_HALF[0], -BLOCK_HALF[1]],
                        [BLOCK_HALF[0], BLOCK_HALF[1]], [-BLOCK_HALF[0], BLOCK_HALF[1]]])
    holes = tuple(polygon(HOLE_RADIUS, SEGMENTS, (x, 0.0)) for x in HOLE_X)
    cover_z = (BASE_Z[1] + GAP, BASE_Z[1] + GAP + COVER_THICKNESS)
    base = Product("base", solids=[prism(outline, *BASE_Z, holes)])
    cover = Product("cover", solids=[prism(outline, *cover_z, holes)])
    screw = Product("bolt", solids=[bolt(polygon(SHANK_RADIUS, SEGMENTS), polygon(HEAD_RADIUS, 6),
                                         SHANK_LENGTH, HEAD_HEIGHT)])
    bolt_set = Product("bolt_set", children=[(screw, placement((x, 0.0, 0.0), turn))
                                             for x, turn in zip(HOLE_X, BOLT_TURNS_DEG)])
    return Product("joint", children=[(base, np.eye(4)), (cover, np.eye(4)),
                                      (bolt_set, placement((0.0, 0.0, cover_z[1] + GAP)))])


def main(argv: list[str]) -> int:
    out = Path(argv[1]) if len(argv) > 1 else FIXTURE
    out.write_text(step_text(bolted_joint(), file_name=out.name))
    print(f"wrote {out} ({out.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
