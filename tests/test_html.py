"""The interactive 3D view: one self-contained HTML file that renders in headless Chromium.

The Chromium test runs where Debian's ``chromium`` (installed by ``.ci/install``) is on the
PATH and skips cleanly elsewhere.
"""

from __future__ import annotations

import functools
import html as html_text
import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from jaxavoid.cli import main
from jaxavoid.mission import MissionOptions, run_mission
from jaxavoid.output.html import mission_figure, write_html
from jaxavoid.world.scenario import SCENARIO_DIR, load_scenario

pytest.importorskip("plotly")
STOP = str(SCENARIO_DIR / "extra" / "hall_stop.toml")  # a replan and a static bystander
BROWSERS = ("chromium", "chromium-browser", "google-chrome")
HOOK = ("<script>window.__errors=[];window.addEventListener('error',function(e){"
        "__errors.push(String(e.message))});(function(){var ce=console.error;"
        "console.error=function(){__errors.push([].join.call(arguments,' '));"
        "ce.apply(console,arguments)}})();</script>")
REPORT = ("<script>setTimeout(function(){var c=[].slice.call(document.querySelectorAll("
          "'canvas')).map(function(x){return [x.width,x.height]});document.body.setAttribute("
          "'data-check',JSON.stringify({errors:__errors,canvases:c,plots:document."
          "querySelectorAll('.js-plotly-plot').length}))},2000);</script>")


@functools.cache
def stopped():
    return run_mission(load_scenario(STOP), MissionOptions(nstep=40))


def test_view_has_prisms_paths_plans_obstacles_and_a_time_slider():
    r = stopped()
    fig = mission_figure(r)
    names = [t.name for t in fig.data]
    assert "room prisms" in names and "flown path" in names and "scheduled route" in names
    plans = [n for n in names if n.startswith("plan ")]
    assert len(plans) == len(r.plans) >= 2 and any("replan" in n for n in plans)
    assert "solves (avoid / replan)" in names
    for spec in r.scenario.obstacles:
        assert f"{spec.name}: true motion" in names
        assert f"{spec.name}: predicted motion (each fit)" in names
        assert f"{spec.name} at T (predicted)" in names
    slider = fig.layout.sliders[0]
    assert len(slider.steps) == len(fig.frames) > 10
    uav = names.index("UAV at T")
    T = float(fig.frames[-1].name)
    assert fig.frames[-1].traces[0] == uav
    assert [fig.frames[-1].data[0].x[0], fig.frames[-1].data[0].y[0]] == pytest.approx(
        r.path.at(T)[0][:2].tolist())


def test_html_file_is_self_contained(tmp_path):
    path = write_html(stopped(), tmp_path / "view.html")
    text = path.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>") and "plotly.js" in text.lower()
    assert not re.search(r"<script[^>]+src=", text), "a script loaded from elsewhere"
    assert text.count('class="plotly-graph-div"') == 1


def test_cli_run_writes_the_html_view(tmp_path, capsys):
    view = tmp_path / "report.html"
    assert main(["run", STOP, "--out", str(tmp_path / "out"), "--html", str(view),
                 "--no-cache"]) == 0
    assert view.stat().st_size > 1_000_000  # plotly.js embedded
    assert main(["run", STOP, "--out", str(tmp_path / "out"), "--html",
                 str(tmp_path / "report.txt")]) == 2
    assert "--html" in capsys.readouterr().err


def _browser():
    return next((shutil.which(b) for b in BROWSERS if shutil.which(b)), None)


def _chromium(browser, tmp_path, *args):
    cmd = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
           "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1200,800",
           "--virtual-time-budget=15000", "--enable-logging=stderr", "--v=0", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=180)


def test_html_view_renders_in_headless_chromium(tmp_path):
    browser = _browser()
    if browser is None:
        pytest.skip("no Chromium on this machine (.ci/install installs Debian's chromium)")
    from PIL import Image

    text = write_html(stopped(), tmp_path / "view.html").read_text(encoding="utf-8")
    probe = tmp_path / "probe.html"
    probe.write_text(text.replace("<body>", "<body>" + HOOK, 1).replace(
        "</body>", REPORT + "</body>", 1), encoding="utf-8")
    out = _chromium(browser, tmp_path, "--dump-dom", probe.as_uri())
    assert out.returncode == 0, out.stderr[-2000:]
    found = re.search(r'data-check="([^"]*)"', out.stdout)
    assert found, "the page did not finish rendering: " + out.stderr[-2000:]
    check = json.loads(html_text.unescape(found.group(1)))
    assert check["errors"] == [], check["errors"]
    assert check["plots"] == 1
    assert any(w > 100 and h > 100 for w, h in check["canvases"]), check["canvases"]
    assert "Uncaught" not in out.stderr
    shot = tmp_path / "view.png"
    out = _chromium(browser, tmp_path, f"--screenshot={shot}", (tmp_path / "view.html").as_uri())
    assert out.returncode == 0 and shot.exists(), out.stderr[-2000:]
    with Image.open(shot) as im:
        rgb = np.asarray(im.convert("RGB"), int)
    assert rgb.shape[:2] == (800, 1200)
    blue = np.all(np.abs(rgb - [31, 119, 180]) < 40, axis=-1)  # the flown path (WebGL)
    assert blue.sum() > 800, blue.sum()
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 50  # a scene, not a blank page
