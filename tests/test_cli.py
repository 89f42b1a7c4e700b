"""The command line: outcomes, exit codes, and bad input that writes nothing."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import trimesh

from asmwarp.cli import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, main
from asmwarp.config import CacheConfig

ROOT = Path(__file__).resolve().parents[1]


def write_peg_folder(folder: Path) -> Path:
    from asmwarp.fixtures import peg_in_hole

    folder.mkdir(parents=True, exist_ok=True)
    peg_in_hole().save(folder)
    return folder


def test_plan_path_then_check_on_a_folder(tmp_path, capsys):
    src = write_peg_folder(tmp_path / "peg")
    out = tmp_path / "plan.json"
    code = main(["plan-path", str(src), "--part", "peg", "--device", "cpu", "--seed", "1", "--out", str(out)])
    assert code == EXIT_OK
    plan = json.loads(out.read_text())
    assert plan["status"] == "success" and plan["device"] == "cpu" and plan["seed"] == 1
    assert plan["assembly"]["source"] == str(src.resolve())
    step = plan["disassembly"][0]
    assert step["parts"] == ["peg"] and step["actions"][0]["label"] == "+z"
    assert main(["check", str(out)]) == EXIT_OK
    assert "VALID" in capsys.readouterr().out


def test_a_reader_failure_is_one_line_of_bad_input(tmp_path, capsys, monkeypatch):
    """A STEP or USD reader (or the mesh library under it) that raises its own error, such as an
    ImportError of a package it needs, ends in the one-line message naming the file, exit 2."""
    import asmwarp.step_import

    def broken(*args, **kwargs):
        raise ImportError("No module named 'networkx'")

    monkeypatch.setattr(asmwarp.step_import, "load_step_assembly", broken)
    case = tmp_path / "case.step"
    case.write_text("ISO-10303-21;\n")
    out = tmp_path / "plan.json"
    assert main(["plan", str(case), "--device", "cpu", "--out", str(out)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "case.step" in err and "could not be read (ImportError: No module named 'networkx')" in err
    assert err.count("\n") == 1 and not out.exists()


def test_set_changes_the_planner_and_the_plan_records_it(tmp_path):
    """``--set`` reaches the search: with no push allowed (search.max_depth=0) the search ends
    exhausted at the root; a dead zone is written into the plan's configuration, and the check,
    which keeps the defaults, still passes the plan."""
    src = write_peg_folder(tmp_path / "peg")
    out = tmp_path / "plan.json"
    argv = ["plan-path", str(src), "--part", "peg", "--device", "cpu", "--out", str(out)]
    assert main(argv + ["--set", "search.max_depth=0"]) == EXIT_FAILED
    assert json.loads(out.read_text())["disassembly"][0]["status"] == "exhausted"
    assert main(argv + ["--set", "sim.dead_zone_fraction=0.25", "--set", "search.max_depth=3"]) == EXIT_OK
    plan = json.loads(out.read_text())
    assert plan["config"]["sim"]["dead_zone_fraction"] == 0.25 and plan["config"]["search"]["max_depth"] == 3
    assert main(["check", str(out)]) == EXIT_OK


def test_check_rejects_a_tampered_plan(tmp_path, capsys):
    src = write_peg_folder(tmp_path / "peg")
    out = tmp_path / "plan.json"
    assert main(["plan-path", str(src), "--part", "peg", "--device", "cpu", "--out", str(out)]) == EXIT_OK
    plan = json.loads(out.read_text())
    # push every frame sideways by 0.3 (input units): straight through the block's wall
    for frame in plan["disassembly"][0]["frames"][1:]:
        frame["peg"][0][3] += 0.3
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(plan))
    assert main(["check", str(bad)]) == EXIT_FAILED
    assert "INVALID" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv_tail,reason",
    [
        (["plan-path", "{missing}", "--part", "peg"], "does not exist"),
        (["plan-path", "{empty}", "--part", "peg"], "contains no mesh files"),
        (["plan-path", "{peg}", "--part", "nope"], "has no part 'nope'"),
        (["plan-path", "builtin:nothing", "--part", "x"], "no such built-in"),
        (["plan-path", "{peg}", "--part", "peg", "--device", "tpu"], "not an available Warp device"),
        (["plan-path", "{nan}", "--part", "a"], "NaN or inf"),
        (["plan-path", "{open}", "--part", "a"], "not watertight"),
        (["check", "{garbage}"], "not a readable JSON plan"),
        (["plan-path", "{overlap}", "--part", "a"], "overlap by"),
        (["plan-path", "{duplicate}", "--part", "a"], "overlap by 100"),
        (["plan-path", "{peg}", "--part", "peg", "--set", "sim.no_such_field=1"], "SimConfig has no field"),
        (["plan-path", "{peg}", "--part", "peg", "--set", "physics.dt=1"], "no section 'physics'"),
        (["plan-path", "{peg}", "--part", "peg", "--set", "search.max_depth=two"], "'two' is not a int"),
        (["plan-path", "{peg}", "--part", "peg", "--set", "search.force"], "is not SECTION.FIELD=VALUE"),
        (["plan-path", "{peg}", "--part", "peg", "--set", "search.force=0"], "must be positive"),
        (["plan-path", "{peg}", "--part", "peg", "--set", "sequence.queue_order=shuffled"], "no section 'sequence'"),
        (["plan", "{peg}", "--set", "sequence.queue_order=sorted"], "queue_order 'sorted': use one of volume"),
    ],
)
def test_bad_input_exits_2_naming_the_file_and_writes_nothing(tmp_path, capsys, argv_tail, reason):
    peg = write_peg_folder(tmp_path / "peg")
    (tmp_path / "empty").mkdir()
    nan = tmp_path / "nan"
    nan.mkdir()
    trimesh.creation.box().export(nan / "b.obj")
    (nan / "a.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 nan 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    opened = tmp_path / "open"
    opened.mkdir()
    trimesh.creation.box().export(opened / "b.obj")
    box = trimesh.creation.box()
    trimesh.Trimesh(box.vertices, box.faces[:-2]).export(opened / "a.obj")
    (tmp_path / "garbage.json").write_text("{not json")
    overlap = tmp_path / "overlap"
    overlap.mkdir()
    trimesh.creation.box((2, 2, 2)).export(overlap / "a.obj")
    trimesh.creation.box((2, 2, 2)).apply_translation((1.0, 0, 0)).export(overlap / "b.obj")  # 50%
    duplicate = tmp_path / "duplicate"  # the same part twice: every point on the other's surface
    duplicate.mkdir()
    for name in ("a", "b", "c"):
        trimesh.creation.box((2, 2, 2)).apply_translation((3.0 if name == "c" else 0.0, 0, 0)).export(
            duplicate / f"{name}.obj")
    paths = {"missing": tmp_path / "missing", "empty": tmp_path / "empty", "peg": peg, "nan": nan,
             "open": opened, "garbage": tmp_path / "garbage.json", "overlap": overlap, "duplicate": duplicate}
    out = tmp_path / "out.json"
    argv = [a.format(**paths) for a in argv_tail]
    if argv[0] in ("plan", "plan-path"):
        argv += ["--out", str(out)]
    assert main(argv) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert reason in err
    assert err.count("\n") == 1  # one clear message
    assert not out.exists()


def test_prepare_cli_reports_parts(tmp_path, capsys):
    src = write_peg_folder(tmp_path / "peg")
    dst = tmp_path / "prepared"
    assert main(["prepare", str(src), str(dst)]) == EXIT_OK
    assert sorted(p.name for p in dst.iterdir()) == ["block.obj", "peg.obj", "prepare.json"]
    report = capsys.readouterr().out
    assert "peg" in report and "block" in report


def test_simulate_prints_motion(capsys):
    """Two steps of the peg pushed up, each printed; the grids' size is stated for the precision
    asked for (float16: 2 bytes per node of the two grids)."""
    assert main(["simulate", "builtin:peg_in_hole", "--part", "peg", "--force", "0", "0", "100", "--steps", "2",
                 "--device", "cpu", "--grid-precision", "float16"]) == EXIT_OK
    out = capsys.readouterr().out
    assert out.count("step ") >= 2 and "contacts" in out
    from asmwarp.fixtures import peg_in_hole
    from asmwarp.simulation import Scene

    nodes = sum(b.sdf.values.size for b in Scene.build(peg_in_hole(), device="cpu").bodies)
    assert f"grids {2 * nodes / 2**20:.1f} MiB (float16)" in out


def test_help_states_units():
    proc = subprocess.run([sys.executable, "-m", "asmwarp.cli", "plan-path", "--help"], capture_output=True,
                          text=True, check=True)
    assert "[s]" in proc.stdout and "units" in proc.stdout


def test_wheel_installs_kernels_under_asmwarp_only(tmp_path):
    """`kernels/` ships as asmwarp.kernels, never as a top-level `kernels` package (PyPI has one)."""
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                           "-w", str(tmp_path), str(ROOT)], capture_output=True, text=True)
    if proc.returncode != 0:
        pytest.fail(proc.stderr)
    (wheel,) = tmp_path.glob("asmwarp-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "asmwarp/kernels/rollout.py" in names and "asmwarp/kernels/sdf.py" in names
    assert "asmwarp/schemas/plan.schema.json" in names
    assert not any(n.startswith("kernels/") for n in names)
    import asmwarp.kernels.rollout as rollout

    assert Path(rollout.__file__).name == "rollout.py"
    assert np.isfinite(rollout.ACC_LEN)


def test_readme_demo_plans_and_checks_the_peg(tmp_path, capsys):
    """The README's first command: the built-in peg comes out along +z and the plan checks."""
    out = tmp_path / "demo_plan.json"
    assert main(["demo", "--device", "cpu", "--out", str(out)]) == EXIT_OK
    plan = json.loads(out.read_text())
    assert plan["status"] == "success"
    assert [a["label"] for a in plan["disassembly"][0]["actions"]] == ["+z"]
    printed = capsys.readouterr().out
    assert "plan check: VALID" in printed and "+z: moved" in printed


def test_plan_cli_on_a_multi_part_builtin(tmp_path, capsys):
    """A sequence plan through the CLI, here on half-precision grids, which the plan records."""
    out = tmp_path / "plan.json"
    assert main(["plan", "builtin:box_with_lid", "--device", "cpu", "--grid-precision", "float16", "--out", str(out)]) == EXIT_OK
    plan = json.loads(out.read_text())
    assert plan["config"]["sim"]["grid_precision"] == "float16"
    assert plan["sequence"]["order"][0] == "lid" and plan["sequence"]["remaining"] == ["base"]
    captured = capsys.readouterr()
    assert "order: lid ->" in captured.out
    assert captured.err == ""  # stderr is no terminal here: no live line


def test_cache_command_reports_prunes_and_clears(tmp_path, monkeypatch, capsys):
    """``asmwarp cache``: the folder, entry count and limit; ``prune`` to the limit, least recently
    used first, and the abandoned writes; ``clear``, which spares a write in progress; a limit
    that is no byte count is bad input (exit 2)."""
    import os

    cache = tmp_path / "cache"
    cache.mkdir()
    monkeypatch.setenv("ASMWARP_CACHE_DIR", str(cache))
    for k, size in enumerate((300, 200, 100)):  # entry0 is the most recently used
        (cache / f"entry{k}.npz").write_bytes(b"x" * size)
        os.utime(cache / f"entry{k}.npz", (2000.0 - k, 2000.0 - k))
    (cache / ".entry9.npz.abc.tmp").write_bytes(b"x" * 50)  # a write in progress is no entry
    killed = cache / ".entry8.npz.def.tmp"  # a write whose process was killed two hours ago
    killed.write_bytes(b"x" * 70)
    os.utime(killed, (time.time() - 2 * CacheConfig().abandoned_write_s,) * 2)
    monkeypatch.setenv("ASMWARP_CACHE_MAX_BYTES", "0")
    assert main(["cache"]) == EXIT_OK
    out = capsys.readouterr().out
    assert str(cache) in out and "3 grid(s)" in out and "limit none" in out and "1 abandoned write(s)" in out
    monkeypatch.setenv("ASMWARP_CACHE_MAX_BYTES", "500")
    assert main(["cache", "prune"]) == EXIT_OK
    out = capsys.readouterr().out
    assert "removed 2 file(s)" in out and "abandoned" not in out  # entry2 and the killed write
    assert sorted(p.name for p in cache.glob("*.npz")) == ["entry0.npz", "entry1.npz"]
    assert main(["cache", "clear"]) == EXIT_OK
    assert "removed 2 file(s)" in capsys.readouterr().out
    assert sorted(p.name for p in cache.iterdir()) == [".entry9.npz.abc.tmp"]
    monkeypatch.setenv("ASMWARP_CACHE_MAX_BYTES", "-1")
    assert main(["cache"]) == EXIT_BAD_INPUT
    assert "ASMWARP_CACHE_MAX_BYTES" in capsys.readouterr().err


def test_version_flag_prints_the_installed_version():
    """``asmwarp --version``: the version of the installed distribution, which is the checkout's own."""
    import importlib.metadata

    import asmwarp

    proc = subprocess.run([sys.executable, "-m", "asmwarp.cli", "--version"], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)
    assert proc.returncode == EXIT_OK, proc.stderr
    assert proc.stdout == f"asmwarp {importlib.metadata.version('asmwarp')}\n"
    # the fallback of a checkout that was never installed says the same
    tomllib = pytest.importorskip("tomllib", reason="reads pyproject.toml with Python 3.11's TOML reader")
    assert asmwarp.__version__ == tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]


def _doctor(capsys) -> dict[str, str]:
    """``asmwarp doctor``'s lines, keyed by the text before the first ': ' (or the whole line)."""
    assert main(["doctor"]) == EXIT_OK
    lines = {}
    for line in capsys.readouterr().out.splitlines():
        key, sep, rest = line.strip().partition(": ")
        lines[key] = rest
    return lines


def test_doctor_reports_versions_devices_extras_and_caches(tmp_path, monkeypatch, capsys):
    """``asmwarp doctor``: every value is the one the library itself reports; a missing extra and a
    cache folder not made yet say so."""
    import importlib.metadata
    import platform

    import numpy
    import warp as wp

    import asmwarp
    from asmwarp.cli import OPTIONAL_EXTRAS

    cache = tmp_path / "sdf"
    (cache / "sub").mkdir(parents=True)
    (cache / "a.npz").write_bytes(b"x" * 1000)
    (cache / "sub" / ".b.npz.abc.tmp").write_bytes(b"y" * 234)  # a write in progress counts too
    monkeypatch.setenv("ASMWARP_CACHE_DIR", str(cache))
    out = _doctor(capsys)
    assert out[f"asmwarp {importlib.metadata.version('asmwarp')}"].startswith(str(Path(asmwarp.__file__).parent))
    assert out[f"Python {platform.python_version()}"] == sys.executable
    assert {f"Warp {wp.__version__}", f"NumPy {numpy.__version__}", f"trimesh {trimesh.__version__}"} <= set(out)
    driver = wp.get_cuda_driver_version()
    if driver is None:
        assert out["CUDA driver"].startswith("none found; Warp sees no CUDA device")
    else:
        assert out["CUDA driver"].startswith(f"{driver[0]}.{driver[1]}")
    assert re.findall(r"(?:^|, )([\w:]+) \(", out["devices"]) == [d.alias for d in wp.get_devices()]
    for extra, dist, _ in OPTIONAL_EXTRAS:
        try:
            assert out[extra].startswith(f"{dist} {importlib.metadata.version(dist)};")
        except importlib.metadata.PackageNotFoundError:
            assert out[extra].startswith(f"not installed (pip install 'asmwarp[{extra}]')")
    assert out["SDF grids"] == f"{cache}: 2 file(s), 0.0 MiB (1234 bytes)"
    kernels = Path(wp.config.kernel_cache_dir)
    files = [f for f in kernels.rglob("*") if f.is_file()] if kernels.is_dir() else None
    assert out["Warp kernels"] == (f"{kernels}: absent (made on first use)" if files is None else
                                   f"{kernels}: {len(files)} file(s), {sum(f.stat().st_size for f in files) / 2**20:.1f} "
                                   f"MiB ({sum(f.stat().st_size for f in files)} bytes)")

    real = importlib.metadata.version

    def without_ray(name):
        if name == "ray":
            raise importlib.metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(importlib.metadata, "version", without_ray)
    monkeypatch.setenv("ASMWARP_CACHE_DIR", str(tmp_path / "never-made"))
    out = _doctor(capsys)
    assert out["ray"].startswith("not installed (pip install 'asmwarp[ray]')")
    assert out["SDF grids"] == f"{tmp_path / 'never-made'}: absent (made on first use)"


def test_optional_extras_are_the_projects():
    """The extras the doctor lists are pyproject's, each with the distribution it installs."""
    from asmwarp.cli import OPTIONAL_EXTRAS

    tomllib = pytest.importorskip("tomllib", reason="reads pyproject.toml with Python 3.11's TOML reader")

    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    for extra, dist, _ in OPTIONAL_EXTRAS:
        assert [re.match(r"[\w.-]+", r).group(0) for r in declared[extra]] == [dist]


def test_plan_shows_a_live_line_on_a_terminal(tmp_path):
    """On a terminal (a pseudo-terminal here) ``asmwarp plan`` redraws one status line on stderr:
    the parts out of the total, what it does (the probe, each removal), the time spent and the
    budget left; it erases the line before the summary, and --quiet draws none. ``plan-path``'s
    line, and ``plan``'s for two parts, names the part searched and the depth its BFS has reached."""
    import os
    import pty

    def run(*extra, command=("plan", "builtin:box_with_lid", "--no-assembly")):
        leader, follower = pty.openpty()
        argv = [sys.executable, "-m", "asmwarp.cli", *command, "--device", "cpu", "--out", str(tmp_path / "plan.json"),
                *extra]
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=follower, stdin=subprocess.DEVNULL)
        os.close(follower)
        seen = b""
        while True:
            try:
                chunk = os.read(leader, 4096)
            except OSError:  # the child closed its end
                break
            if not chunk:
                break
            seen += chunk
        out, _ = proc.communicate(timeout=300)
        os.close(leader)
        assert proc.returncode == EXIT_OK, seen.decode(errors="replace")
        return seen.decode(errors="replace"), out.decode()

    err, out = run()
    lines = err.split("\r\x1b[K")
    assert any(re.match(r"\[\d+\.\d s, \d+ s left\] 0 of 3 parts out; probing 3 part\(s\) at depth 1", x) for x in lines)
    assert any(re.match(r"\[\d+\.\d s, \d+ s left\] 1 of 3 parts out; removed lid in 1 action\(s\)", x) for x in lines)
    assert err.rstrip("\r\n").endswith("\r\x1b[K")  # the line is erased before the summary
    assert "success: removed 3 of 4 parts" in out
    quiet, _ = run("--quiet")
    assert "\x1b[K" not in quiet
    err, _ = run(command=("plan-path", "builtin:l_channel", "--part", "slider"))
    assert any(re.match(r"\[\d+\.\d s, \d+ s left\] searching slider \(bfs\): depth [12] reached, \d+ nodes expanded", x)
               for x in err.split("\r\x1b[K"))
    err, _ = run(command=("plan", "builtin:l_channel", "--no-assembly"))  # two parts: one path search
    assert any(re.match(r"\[\d+\.\d s, \d+ s left\] searching slider: depth [12] reached, \d+ nodes expanded", x)
               for x in err.split("\r\x1b[K"))


def test_units_given_for_a_folder_reach_the_plan_and_the_usd_stage(tmp_path, capsys):
    """A folder of meshes names no unit: ``--units mm`` records 0.001 m per unit in the plan, and
    the USD export takes its metersPerUnit from there; an unknown name is bad input."""
    pytest.importorskip("pxr")
    from pxr import Usd, UsdGeom

    src = write_peg_folder(tmp_path / "peg")
    out = tmp_path / "plan.json"
    argv = ["plan-path", str(src), "--part", "peg", "--device", "cpu", "--out", str(out)]
    assert main(argv + ["--units", "mm"]) == EXIT_OK
    plan = json.loads(out.read_text())
    assert (plan["assembly"]["units"], plan["assembly"]["meters_per_unit"]) == ("mm", 1e-3)
    assert main(["export-usd", str(out), "--out", str(tmp_path / "peg.usda")]) == EXIT_OK
    assert UsdGeom.GetStageMetersPerUnit(Usd.Stage.Open(str(tmp_path / "peg.usda"))) == pytest.approx(1e-3)
    capsys.readouterr()
    out.unlink()
    assert main(argv + ["--units", "furlong"]) == EXIT_BAD_INPUT
    assert "--units furlong: is not a length unit" in capsys.readouterr().err and not out.exists()
