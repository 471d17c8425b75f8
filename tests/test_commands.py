"""The command line: outputs checked before the work, atomic files, fall-backs, progress, cache."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from jaxavoid.cli import command_parsers, main
from jaxavoid.commands.common import COMPILE_MESSAGE, EXIT_FALLBACK
from jaxavoid.output import files

ROOT = Path(__file__).resolve().parent.parent
HALL_ROOM = str(ROOT / "scenarios" / "rooms" / "hall.toml")


@pytest.fixture
def no_work(monkeypatch):
    """Makes every command's first step of real work fail loudly."""
    import jaxavoid.world.scenario as scenario

    def boom(*a, **k):
        raise AssertionError("the work started before the outputs were checked")

    monkeypatch.setattr(scenario, "load_scenario", boom)
    monkeypatch.setattr(scenario, "paper_scenarios", boom)
    monkeypatch.setattr(scenario, "load_room", boom)


@pytest.mark.parametrize("argv", [
    ["run", "hall_static"],
    ["demo"],
    ["sweep", "hall_static"],
    ["montecarlo", "hall_static", "--draws", "20"],
])
def test_existing_file_as_out_fails_before_the_work(tmp_path, capsys, no_work, argv):
    existing = tmp_path / "results.txt"
    existing.write_text("keep me")
    assert main(argv + ["--out", str(existing)]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "not a directory" in err
    assert existing.read_text() == "keep me"


def test_scan_to_an_unwritable_place_fails_before_fitting(tmp_path, capsys, monkeypatch):
    import jaxavoid.scan as scan

    monkeypatch.setattr(scan, "scan_to_room", lambda *a, **k: pytest.fail("fitted anyway"))
    cloud = str(ROOT / "scenarios" / "scans" / "hall_mls.pcd")
    assert main(["scan", cloud, "--out", "/proc/room.toml"]) == 2
    assert "--out = '/proc/room.toml'" in capsys.readouterr().err
    assert main(["scan", cloud, "--out", str(tmp_path / "r.toml"), "--figure",
                 str(tmp_path)]) == 2
    assert "--figure" in capsys.readouterr().err


def test_bad_home_is_rejected_before_anything_is_written(tmp_path, capsys, no_work):
    out = tmp_path / "out"
    assert main(["run", "hall_static", "--out", str(out), "--home", "95,200"]) == 2
    assert "home_lat" in capsys.readouterr().err
    assert not out.exists()
    assert main(["run", "hall_static", "--out", str(out), "--home", "north"]) == 2
    assert "LAT,LON" in capsys.readouterr().err


def test_a_failed_write_after_the_work_saves_to_a_fallback(tmp_path, capsys, monkeypatch):
    """The route is planned, writing it where asked fails: it is saved elsewhere (exit 3)."""
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    wanted = tmp_path / "route.toml"
    original = files.write_text

    def flaky(path, text):
        if Path(path) == wanted:
            raise PermissionError(13, "Permission denied", str(path))
        return original(path, text)

    monkeypatch.setattr(files, "write_text", flaky)
    code = main(["route", HALL_ROOM, "--start", "2,6,1.2", "--goal", "20,6,1.2", "--out",
                 str(wanted), "--voxel", "0.3"])
    assert code == EXIT_FALLBACK
    err = capsys.readouterr().err
    assert "saving the results to" in err
    saved = list((tmp_path / "tmp").glob("jaxavoid-route-*/route.toml"))
    assert len(saved) == 1 and "[route]" in saved[0].read_text()
    assert str(saved[0].parent) in err and not wanted.exists()


def test_atomic_write_keeps_the_old_file_when_it_fails(tmp_path):
    target = tmp_path / "report.json"
    target.write_text("old")
    with pytest.raises(RuntimeError), files.atomic_open(target, "w") as f:
        f.write("half a fi")
        raise RuntimeError("disk full")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["report.json"]  # no temporary left
    files.write_text(target, "new")
    assert target.read_text() == "new"


def test_check_dir_and_check_file(tmp_path):
    assert files.check_dir(tmp_path / "a" / "b").is_dir()
    (tmp_path / "f").write_text("")
    with pytest.raises(files.OutputError, match="not a directory"):
        files.check_dir(tmp_path / "f")
    with pytest.raises(files.OutputError, match="is a directory"):
        files.check_file(tmp_path, "--figure")
    with pytest.raises(files.OutputError, match="must end with .png"):
        files.check_file(tmp_path / "x.jpg", "--figure", suffixes=(".png",))


def test_every_command_has_the_cache_flags():
    parsers = command_parsers()
    assert set(parsers) == {"run", "demo", "sweep", "montecarlo", "scan", "route", "sensitivity",
                            "fit-weights"}
    for name, parser in parsers.items():
        usage = parser.format_usage()
        assert "[--cache-dir CACHE_DIR]" in usage and "[--no-cache]" in usage, (name, usage)
        assert parser.get_default("no_cache") is False, name


def test_setup_jax_turns_the_persistent_cache_on(tmp_path):
    script = ("import argparse, jax\n"
              "from jaxavoid.commands.common import setup_jax\n"
              f"setup_jax(argparse.Namespace(cache_dir={str(tmp_path)!r}))\n"
              "print(jax.config.jax_compilation_cache_dir, jax.config.jax_enable_x64)\n")
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [str(tmp_path), "True"]


def test_the_public_cache_switch_takes_the_environment_and_survives_a_read_only_place(tmp_path):
    """``jaxavoid.enable_compilation_cache``, for notebooks and planners: the directory from
    ``$JAXAVOID_CACHE_DIR`` (created), and a place that cannot be created leaves the cache off
    with a warning, not an exception (run in a fresh process: the setting is global)."""
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    script = ("import warnings, jax, jaxavoid as ja\n"
              "print(ja.enable_compilation_cache())\n"
              "with warnings.catch_warnings(record=True) as w:\n"
              "    warnings.simplefilter('always')\n"
              f"    print(ja.enable_compilation_cache({str(blocker / 'cache')!r}))\n"
              "print(jax.config.jax_compilation_cache_dir, len(w),\n"
              "      'disabled' in str(w[0].message))\n")
    env = {**os.environ, "JAXAVOID_CACHE_DIR": str(tmp_path / "from_env")}
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                         text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr
    first, second, last = out.stdout.strip().splitlines()
    assert first == str(tmp_path / "from_env") and (tmp_path / "from_env").is_dir()
    assert second == "None"
    assert last.split() == [str(tmp_path / "from_env"), "1", "True"]


def test_run_says_it_is_compiling_and_for_how_long(tmp_path, capsys):
    assert main(["run", "hall_static", "--out", str(tmp_path), "--no-cache"]) == 0
    captured = capsys.readouterr()
    assert f"{COMPILE_MESSAGE}: done in" in captured.err
    assert "flying the mission in closed loop: done in" in captured.err
    assert json.loads((tmp_path / "report.json").read_text())["status"] == "completed"
