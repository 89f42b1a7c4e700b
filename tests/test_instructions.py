"""Assembly instruction sheets (issue 8), checked against the plan they come from.

The plan of a 5-part stack (a base and four identical washers on its post) is made once per
module. References: the fixture's construction (the washers are translated copies of each
other), the plan's own actions (each assembly step replays a removal backwards), an independent
distance check on dense surface samples, and screw motions built in closed form.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image
from scipy.spatial import cKDTree

from asmwarp import fixtures
from asmwarp.assembly import InputError, assembly_from_meshes
from asmwarp.config import SequenceConfig
from asmwarp.instructions import (
    BOM_FILE,
    HTML_FILE,
    MARKDOWN_FILE,
    InstructionsConfig,
    add_arguments,
    bill_of_materials,
    instruction_sheet,
    run_cli,
    step_motions,
    write_instructions,
)
from asmwarp.plan import Step
from asmwarp.sequence import plan_assembly
from asmwarp.status import Status

CONFIG = InstructionsConfig()
SAMPLES = 20_000
"""Surface samples per part of the independent distance check [-]."""
SAMPLE_SEED = 0
LIFT = 1.0
"""Start poses sit this far beyond where each washer's removal frees it [unit]: the connection
path is then a short straight line (OMPL's validity checks dominate the module's time)."""

AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}
VECTOR = r"[+\u2212][XYZ]|\([^)]*\)"
# a motion may open the sentence, capitalised
MOVE = re.compile(rf"(?:insert|move)(?: downward| upward)? along ({VECTOR})", re.IGNORECASE)
TURN = re.compile(r"turn (once|[\d.]+ times|by [\d.]+\u00b0) (clockwise|counter-clockwise) about ([XYZ]|\([^)]*\))", re.IGNORECASE)


def parse_vector(text: str) -> np.ndarray:
    """The direction a sheet names: "+X" .. "−Z", "Z" or "(0.6, 0, −0.8)"."""
    text = text.replace("\u2212", "-")
    if text.startswith("("):
        return np.array([float(v) for v in text.strip("()").split(",")])
    return (-1.0 if text[0] == "-" else 1.0) * np.array(AXES[text[-1]])


def reversed_pushes(step: dict) -> list[np.ndarray]:
    """The travel directions of an assembly step's force actions, consecutive equal ones once."""
    out = []
    for a in step["actions"]:
        if a["kind"] == "force":
            d = -np.asarray(a["axis"]) if a.get("reversed") else np.asarray(a["axis"])
            if not out or not np.allclose(out[-1], d):
                out.append(d)
    return out


def step_sections(markdown: str) -> list[str]:
    return re.split(r"^## Step \d+", markdown, flags=re.M)[1:]


@pytest.fixture(scope="module")
def stack():
    """stack(layers=5) and its plan with assembly steps, start poses straight above."""
    asm = fixtures.stack(layers=5)
    truth = asm.meta["sequence"]
    starts = {p: trimesh.transformations.translation_matrix(np.asarray(d) * (truth["travel"][p] + LIFT))
              for p, d in truth["directions"].items()}
    plan = plan_assembly(asm, rng=np.random.default_rng(0), seed=0, device="cpu", assemble=True, start_poses=starts,
                         seq=SequenceConfig(path_time=60.0, sequence_time=600.0))
    assert plan["status"] == "success" and len(plan["assembly_steps"]) == 4, plan["sequence"]["reasons"]
    return asm, json.loads(json.dumps(plan))


@pytest.fixture(scope="module")
def sheet(stack, device, tmp_path_factory):
    asm, plan = stack
    out = tmp_path_factory.mktemp("sheet") / "stack"
    files = write_instructions(plan, asm, out, config=CONFIG, device=device)
    return out, files


def test_files_written(sheet, stack):
    out, files = sheet
    _, plan = stack
    names = [f.name for f in files]
    assert names[:3] == [HTML_FILE, MARKDOWN_FILE, BOM_FILE]
    assert names[3:] == [f"step_{k:02d}.png" for k in range(1, len(plan["assembly_steps"]) + 1)]
    assert sorted(p.name for p in out.iterdir()) == sorted(names)
    # nothing left over beside the folder from its staging
    assert [p.name for p in out.parent.iterdir()] == [out.name]


def test_bom_counts_the_identical_washers(sheet, stack):
    asm, _ = stack
    washers = [p for p in asm.part_ids if p.startswith("layer")]
    # reference: the washers are translated copies of each other
    first = asm.parts[asm.index(washers[0])].mesh
    for pid in washers[1:]:
        mesh = asm.parts[asm.index(pid)].mesh
        shift = mesh.bounds[0] - first.bounds[0]
        np.testing.assert_allclose(np.sort(mesh.vertices - shift, axis=0), np.sort(first.vertices, axis=0), atol=1e-9)
    out, _ = sheet
    with open(out / BOM_FILE, newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["part"], int(r["quantity"])) for r in rows] == [("base", 1), ("layer", 4)]
    assert sum(int(r["quantity"]) for r in rows) == 5
    assert sorted(rows[1]["part_ids"].split()) == washers
    md = (out / MARKDOWN_FILE).read_text()
    assert md.index("## Bill of materials") < md.index("## Step 1")


def test_one_step_per_assembly_step_with_the_plan_directions(sheet, stack):
    out, _ = sheet
    _, plan = stack
    sections = step_sections((out / MARKDOWN_FILE).read_text())
    assert len(sections) == len(plan["assembly_steps"])
    for section, step in zip(sections, plan["assembly_steps"]):
        assert section.split("\n", 1)[0].startswith(f": {step['parts'][0]} ")
        moves = [parse_vector(m) for m in MOVE.findall(section)]
        expected = reversed_pushes(step)
        assert len(moves) == len(expected) >= 1, section
        for got, want in zip(moves, expected):
            np.testing.assert_allclose(got, want, atol=1e-6)
        # the stack's washers go straight down
        assert "downward along \u2212Z" in section


def _cloud(mesh: trimesh.Trimesh) -> np.ndarray:
    points, _ = trimesh.sample.sample_surface(mesh, SAMPLES, seed=SAMPLE_SEED)
    return np.concatenate([points, mesh.vertices])


def test_touches_agree_with_an_independent_distance_check(sheet, stack):
    asm, plan = stack
    out, _ = sheet
    lo, hi = asm.bounds()
    tolerance = CONFIG.touch_tolerance * float(np.linalg.norm(hi - lo))
    clouds = {p.id: _cloud(p.mesh) for p in asm.parts}
    trees = {pid: cKDTree(c) for pid, c in clouds.items()}
    placed = [p for p in asm.part_ids if p not in {q for s in plan["assembly_steps"] for q in s["parts"]}]
    sections = step_sections((out / MARKDOWN_FILE).read_text())
    for section, step in zip(sections, plan["assembly_steps"]):
        (new,) = step["parts"]
        near = []
        for other in placed:
            # sampled distances exceed the true one by at most the sample spacing
            distance = float(trees[other].query(clouds[new])[0].min())
            assert abs(distance - tolerance) > 0.2 * tolerance, (new, other, distance)
            if distance <= tolerance:
                near.append(other)
        listed = re.search(r"Touches: (.*)\.", section).group(1).split(", ")
        assert listed == near, (new, listed, near)
        placed.append(new)


class _Tags(HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags: list[tuple[str, dict]] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


def test_page_works_offline(sheet, stack):
    out, _ = sheet
    _, plan = stack
    text = (out / HTML_FILE).read_text()
    parser = _Tags()
    parser.feed(text)
    tags = [t for t, _ in parser.tags]
    assert "script" not in tags and "link" not in tags and "<script" not in text.lower()
    assert "http://" not in text and "https://" not in text
    images = [a for t, a in parser.tags if t == "img"]
    assert len(images) == len(plan["assembly_steps"])
    rc = CONFIG.render
    arrow = np.array([round(255 * c) for c in CONFIG.arrow_color])
    for attrs in images:
        path = out / attrs["src"]
        assert "/" not in attrs["src"] and path.is_file()
        with Image.open(path) as image:
            assert image.size == (rc.panel_width, rc.panel_height) == (int(attrs["width"]), int(attrs["height"]))
            pixels = np.asarray(image.convert("RGB")).reshape(-1, 3).astype(int)
        # every washer comes down a visible arrow
        assert np.sum(np.all(np.abs(pixels - arrow) <= 2, axis=1)) > CONFIG.arrow_head_length


SCREENS = {"desktop": (1280, 900), "phone": (390, 844)}
"""Viewports of the browser test [CSS px]: a desktop window and a phone's width."""
INK = 0.01
"""Least share of a screenshot's pixels that are not the page's white for it to show a page [-]."""


def test_the_sheet_in_a_browser_at_desktop_and_phone_width(sheet, stack, tmp_path):
    """Headless Chromium (``tests/browser.py``, the network off) opens ``index.html`` from disk:
    every picture loads, no console error, every step is there, and at a phone's 390 px nothing
    runs past the right edge (the page's scroll width is its client width); a screenshot at each
    width shows the page, not a blank."""
    from browser import Browser, find_browser

    executable = find_browser()
    if executable is None:
        pytest.skip("no Chromium on PATH (.ci/run installs the distribution's chromium)")
    out, _ = sheet
    _, plan = stack
    browser = Browser(executable)
    try:
        for name, (width, height) in SCREENS.items():
            browser.open((out / HTML_FILE).resolve().as_uri(), width=width, height=height)
            page = json.loads(browser.evaluate(
                "JSON.stringify({images: document.images.length, loaded: [...document.images].filter("
                "i => i.complete && i.naturalWidth > 0).length, steps: document.querySelectorAll('.step').length, "
                "scroll: document.documentElement.scrollWidth, client: document.documentElement.clientWidth})"))
            assert page["images"] == page["loaded"] == len(plan["assembly_steps"]), (name, page)
            assert page["steps"] == len(plan["assembly_steps"]), (name, page)
            # the page lays out at the window's width (a desktop's scroll bar takes its share; a
            # phone lays out at 390, not at the 980 of a page without a viewport) and fits it
            assert page["client"] <= width and page["scroll"] <= page["client"], (name, page)
            if name == "phone":
                assert page["client"] == width, page
            assert browser.errors() == [], name
            shot = tmp_path / f"{name}.png"
            shot.write_bytes(browser.screenshot())
            with Image.open(shot) as image:
                assert image.size == (width, height)
                pixels = np.asarray(image.convert("L"))
            assert np.mean(pixels < 240) > INK, name
    finally:
        browser.close()


def test_a_part_entering_from_below_a_plate_is_shown(tmp_path):
    """A headed pin goes up into a plate from below: from the render's own view (above) the plate
    hides it whole, so the picture is drawn from below, where all of it shows (its share: its
    pixels in the picture over its pixels alone, from the ray caster's part index); with the
    view from above only, the plate is drawn see-through. The pin covers under a twentieth of
    the panel, so it also gets a close-up inset. The sheet says so."""
    from dataclasses import replace

    from asmwarp.instructions import render_steps

    def fine(m):
        return trimesh.Trimesh(*trimesh.remesh.subdivide_to_size(m.vertices, m.faces, 0.5))

    plate = trimesh.boolean.difference([trimesh.creation.box(bounds=[[-4, -4, 0], [4, 4, 1]]),
                                        trimesh.creation.cylinder(0.6, 4.0, sections=32)], engine="manifold")
    pin = trimesh.boolean.union([trimesh.creation.cylinder(0.5, 2.0, sections=32).apply_translation([0, 0, 0.2]),
                                 trimesh.creation.cylinder(1.0, 0.5, sections=32).apply_translation([0, 0, -1.05])],
                                engine="manifold")
    asm = assembly_from_meshes("under", {"plate": fine(plate), "pin": fine(pin)})
    plan = plan_assembly(asm, rng=np.random.default_rng(0), seed=0, device="cpu", assemble=True)
    assert plan["status"] == "success" and plan["assembly_steps"][0]["parts"] == ["pin"]
    files = write_instructions(plan, asm, tmp_path / "sheet", config=CONFIG, device="cpu")
    sheet = instruction_sheet(plan, asm)
    render_steps(plan, asm, sheet, config=CONFIG, device="cpu")
    (step,) = sheet.steps
    assert step.visible_share >= CONFIG.min_visible_share and step.view != 0 and not step.see_through
    assert step.inset
    assert f"Picture: {round(100 * step.visible_share)}% of the new part in view" in (tmp_path / "sheet" / MARKDOWN_FILE).read_text()
    assert len([f for f in files if f.suffix == ".png"]) == 1
    above = replace(CONFIG, view_directions=CONFIG.view_directions[:1])
    sheet = instruction_sheet(plan, asm, config=above)
    render_steps(plan, asm, sheet, config=above, device="cpu")
    (step,) = sheet.steps
    assert step.visible_share < CONFIG.min_visible_share and step.see_through


def test_rewrite_replaces_an_earlier_sheet_and_refuses_other_folders(sheet, stack, tmp_path):
    asm, plan = stack
    out = tmp_path / "sheet"
    write_instructions(plan, asm, out, config=CONFIG)
    (out / "stale.txt").write_text("from before")
    write_instructions(plan, asm, out, config=CONFIG)
    assert not (out / "stale.txt").exists() and (out / HTML_FILE).is_file()
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep")
    with pytest.raises(InputError, match="not an instruction sheet"):
        write_instructions(plan, asm, other, config=CONFIG)
    assert [p.name for p in other.iterdir()] == ["notes.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine", "sheet"]


def test_the_sheet_says_which_parts_come_as_one_piece(stack):
    """A plan's rigid groups (``sequence.rigid_groups``) are named on the sheet with their reason,
    in both formats; a plan with none says nothing of it."""
    from asmwarp.instructions import instruction_sheet, markdown, page

    asm, plan = stack
    assert instruction_sheet(plan, asm).one_piece == []
    grouped = json.loads(json.dumps(plan))
    grouped["sequence"]["rigid_groups"] = [{"name": "servo", "parts": ["a", "b"], "why": "a and b overlap by 36%"}]
    sheet = instruction_sheet(grouped, asm)
    note = "servo (a, b) comes as one piece: a and b overlap by 36%."
    assert sheet.one_piece == [note]
    assert note in markdown(sheet) and note in page(sheet)


def test_plan_without_assembly_steps_is_an_input_error(stack, tmp_path):
    asm, plan = stack
    bare = {k: v for k, v in plan.items() if k != "assembly_steps"}
    with pytest.raises(InputError, match="has no assembly_steps"):
        write_instructions(bare, asm, tmp_path / "x")
    assert not (tmp_path / "x").exists()


def test_cli_function(stack, tmp_path, capsys):
    _, plan = stack
    plan_file = tmp_path / "plan.json"
    plan_file.write_text(json.dumps(plan))
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    out = tmp_path / "cli_sheet"
    assert run_cli(parser.parse_args([str(plan_file), "--out", str(out), "--device", "cpu"])) == 0
    assert (out / HTML_FILE).is_file() and "4 step(s)" in capsys.readouterr().out
    with pytest.raises(InputError, match="does not exist"):
        run_cli(parser.parse_args([str(tmp_path / "missing.json"), "--out", str(out)]))


# ---------------------------------------------------------------------------------------------
# words of motions built in closed form


def _screw(turns: float, drop: float, steps: int, z0: float) -> list[np.ndarray]:
    """Frames of a right-handed rotation by ``turns`` about +z while moving by ``drop`` along z."""
    out = []
    for k in range(steps + 1):
        m = trimesh.transformations.rotation_matrix(2.0 * math.pi * turns * k / steps, (0, 0, 1))
        m[2, 3] = z0 + drop * k / steps
        out.append(m)
    return out


def _step(actions, frames) -> Step:
    return Step(parts=["nut"], status=Status.SUCCESS, frames=[{"nut": np.asarray(f)} for f in frames], actions=actions,
                depth=0, nodes_expanded=0, sim_steps=0, max_penetration=0.0)


def _action(kind, axis, start, end):
    return {"kind": kind, "axis": list(axis), "magnitude": 1.0, "start_frame": start, "end_frame": end, "reversed": True}


@pytest.mark.parametrize(("turns", "sense"), [(-2.0, "clockwise"), (3.0, "counter-clockwise")])
def test_words_of_a_screw(turns, sense):
    # down 2 units in two pushes of 10 frames, then screwed by `turns` while dropping 2 more
    frames = [trimesh.transformations.translation_matrix((0, 0, 4.0 - 0.1 * k)) for k in range(20)]
    frames += _screw(turns, -2.0, 40, 2.0)
    actions = [_action("path", (0, 0, 0), 0, 0), _action("force", (0, 0, 1), 0, 10),
               _action("force", (0, 0, 1), 10, 20), _action("torque", (0, 0, 1), 20, 60)]
    motions = step_motions(_step(actions, frames), centre=np.zeros(3), size=1.0, config=CONFIG)
    assert [m.kind for m in motions] == ["move", "turn"]
    np.testing.assert_allclose(motions[1].angle, 2.0 * math.pi * turns, rtol=1e-9)
    amount = f"{abs(turns):g} times"
    assert [m.words for m in motions] == [
        "insert downward along \u2212Z",
        f"turn {amount} {sense} about Z (seen from +Z), travelling downward along \u2212Z"]
    words = TURN.search(motions[1].words)
    assert words.groups() == (amount, sense, "Z")


def test_words_of_an_oblique_push_and_a_quarter_turn():
    axis = np.array([0.6, 0.0, 0.8])
    frames = [trimesh.transformations.translation_matrix(axis * (1.0 - 0.1 * k)) for k in range(11)]
    frames += [trimesh.transformations.rotation_matrix(-0.5 * math.pi * k / 9, (1, 0, 0)) for k in range(10)]
    actions = [_action("force", axis, 0, 10), _action("torque", (-1, 0, 0), 10, 20)]
    motions = step_motions(_step(actions, frames), centre=np.zeros(3), size=1.0, config=CONFIG)
    assert motions[0].words == "insert along (\u22120.6, 0, \u22120.8)"
    np.testing.assert_allclose(parse_vector(MOVE.search(motions[0].words).group(1)), -axis)
    assert motions[1].words == "turn by 90\u00b0 clockwise about X (seen from +X)"


def test_opposite_turns_stay_two_motions():
    frames = [trimesh.transformations.rotation_matrix(0.05 * math.pi * min(k, 20 - k), (0, 0, 1)) for k in range(21)]
    actions = [_action("torque", (0, 0, -1), 0, 10), _action("torque", (0, 0, 1), 10, 20)]
    motions = step_motions(_step(actions, frames), centre=np.zeros(3), size=1.0, config=CONFIG)
    assert [m.words for m in motions] == ["turn by 90\u00b0 counter-clockwise about Z (seen from +Z)",
                                          "turn by 90\u00b0 clockwise about Z (seen from +Z)"]


def test_an_action_without_axis_is_an_input_error(stack, tmp_path):
    asm, plan = stack
    broken = json.loads(json.dumps(plan))
    next(a for a in broken["assembly_steps"][1]["actions"] if a["kind"] == "force")["axis"] = [0.0, 0.0, 0.0]
    with pytest.raises(InputError, match="step 2 action 1 has no finite non-zero axis"):
        write_instructions(broken, asm, tmp_path / "x")


def test_bom_groups_by_shape_not_by_name():
    box = trimesh.creation.box((1.0, 2.0, 3.0))
    turned = box.copy()
    turned.apply_transform(trimesh.transformations.rotation_matrix(0.7, (1, 1, 0)))
    turned.apply_translation((5.0, 0.0, 0.0))
    other = trimesh.creation.box((1.0, 2.0, 3.1))
    other.apply_translation((0.0, 5.0, 0.0))
    asm = assembly_from_meshes("boxes", {"spacer_a": box, "spacer_b": turned, "block": other})
    rows = bill_of_materials(asm, order=["block", "spacer_b", "spacer_a"])
    assert [(r.item, r.name, r.parts) for r in rows] == [(1, "block", ["block"]), (2, "spacer", ["spacer_b", "spacer_a"])]
    np.testing.assert_allclose(rows[1].size, (3.0, 2.0, 1.0), rtol=1e-3)


GRIPPER_PRODUCTS = {"M3x20": 8, "M3x16": 2, "Laserteil 3": 2, "Bolt_M8": 2, "2024": 1, "7": 2, "plate": 1,
                    "housing_2": 1}
"""Product name -> instances of a gripper-like product tree: screws whose names end in digits, a
name with a space, one with an underscore of its own, names that are only digits, a name with no
suffix and one whose own name ends like a suffix."""


def test_item_names_drop_only_the_importers_instance_suffix():
    """The ids the STEP and USD importers make (``unique_names``) lead back to their product names."""
    from asmwarp.instructions_text import item_name
    from asmwarp.parts import repeated_name, unique_names

    products = [name for name, count in GRIPPER_PRODUCTS.items() for _ in range(count)]
    ids = unique_names(products)
    assert {"M3x20_8", "M3x16_2", "Laserteil 3_2", "Bolt_M8_2", "7_2"} <= set(ids)
    assert [repeated_name(pid, ids) for pid in ids] == products
    by_product = {name: [pid for pid, product in zip(ids, products) if product == name] for name in GRIPPER_PRODUCTS}
    assert {name: item_name(members, ids) for name, members in by_product.items()} == {n: n for n in GRIPPER_PRODUCTS}
    assert item_name(["M3x20_8"], ids) == "M3x20" and item_name(["M3x16_2"], ids) == "M3x16"
    assert item_name(["Bolt_M8_2"], ids) == "Bolt_M8"  # only the last suffix goes
    assert item_name(["Bolt_M8_2"], ["Bolt_M8_2", "nut"]) == "Bolt_M8_2"  # no 'Bolt_M8': the author's name
    assert item_name(["2024"], ids) == "2024" and item_name(["7_2"], ids) == "7"
    # identical parts under different names: the name before their numbers, else their common words
    assert item_name(["M3x20_1", "M3x20_2"], ["M3x20_1", "M3x20_2"]) == "M3x20"  # a CAD tool's own numbering
    assert item_name(["M3x20_1", "M3x20_12"], ["M3x20_1", "M3x20_12"]) == "M3x20"
    assert item_name(["part10", "part11"], ["part10", "part11"]) == "part"  # not 'part1'
    assert item_name(["Laserteil 3_a", "Laserteil 3_b"], ["Laserteil 3_a", "Laserteil 3_b"]) == "Laserteil 3"
    assert item_name(["left", "right"], ["left", "right"]) == "left"


def test_bill_of_materials_of_a_step_product_names_its_products(tmp_path):
    """A STEP file whose products repeat: every item is named by its product, as the file names it."""
    pytest.importorskip("cascadio")
    import importlib.util
    import sys

    from asmwarp.assembly import load_assembly

    data = Path(__file__).resolve().parent / "data"
    spec = importlib.util.spec_from_file_location("make_step_fixture", data / "make_step_fixture.py")
    gen = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = gen  # dataclasses look their module up by name while the class is made
    spec.loader.exec_module(gen)
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    children = []
    for k, (name, count) in enumerate(GRIPPER_PRODUCTS.items()):  # a distinct prism per product
        product = gen.Product(name, solids=[gen.prism(square * (k + 1), 0.0, 2.0 + k)])
        children += [(product, gen.placement((20.0 * k, 20.0 * j, 0.0))) for j in range(count)]
    path = tmp_path / "gripper.step"
    path.write_text(gen.step_text(gen.Product("gripper", children=children), file_name=path.name))
    asm = load_assembly(path)
    rows = bill_of_materials(asm, order=asm.part_ids)
    assert sorted((r.name, r.count) for r in rows) == sorted(GRIPPER_PRODUCTS.items())


def test_sheet_of_a_step_assembly(tmp_path):
    """A STEP file's plan: the sheet loads the file the plan names, in its millimetres, and
    counts the three instances of its bolt as one item."""
    pytest.importorskip("cascadio")
    from asmwarp.assembly import load_assembly
    from asmwarp.plan import PLAN_SCHEMA

    source = Path(__file__).resolve().parent / "data" / "bolts.step"
    asm = load_assembly(source)
    lift = 30.0
    frames = [trimesh.transformations.translation_matrix((0.0, 0.0, lift * (1.0 - k / 10))).tolist() for k in range(11)]
    order = ["cover", "bolt", "bolt_2", "bolt_3"]
    plan = {"schema": PLAN_SCHEMA, "assembly": {"name": asm.name, "source": str(source)}, "parts": asm.part_ids,
            "assembly_steps": [{"parts": [p], "status": "success", "frames": [{p: f} for f in frames],
                                "actions": [_action("force", (0, 0, 1), 0, 10)]} for p in order]}
    write_instructions(plan, None, tmp_path / "sheet", config=CONFIG)
    with open(tmp_path / "sheet" / BOM_FILE, newline="") as fh:
        rows = [(r["part"], int(r["quantity"]), r["part_ids"]) for r in csv.DictReader(fh)]
    assert rows == [("base", 1, "base"), ("cover", 1, "cover"), ("bolt", 3, "bolt bolt_2 bolt_3")]
    md = (tmp_path / "sheet" / MARKDOWN_FILE).read_text()
    assert "size [mm]" in md and "| 3 | bolt | 3 | bolt, bolt_2, bolt_3 | 20 \u00d7 11 \u00d7 9.53 |" in md
    sections = step_sections(md)
    assert [s.split("\n", 1)[0] for s in sections] == [
        ": cover (item 2)", ": bolt (item 3)", ": bolt_2 (bolt, item 3)", ": bolt_3 (bolt, item 3)"]
    assert all("Insert downward along \u2212Z." in s for s in sections)
    # each bolt stands in both plates' holes, 0.5 mm clear of them
    assert [re.search(r"Touches: (.*)\.", s).group(1) for s in sections] == ["base"] + ["base, cover"] * 3
