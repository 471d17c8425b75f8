"""Fleet figures (:mod:`jaxavoid.fleet.figures`) on a hand-made plan: no solve, seconds.

Three UAVs: A and B cross diagonally (closer than required), C aborted and hovers at its
start; member 0 predicts one walking person.
"""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.animation import PillowWriter
from matplotlib.collections import PathCollection
from matplotlib.figure import Figure
from PIL import Image

from jaxavoid.errors import FleetError
from jaxavoid.fleet import FleetMember, FleetPlan, TimedPath, conflicts, required_separation
from jaxavoid.fleet.figures import (
    MAX_FRAMES,
    animate_fleet,
    animation_times,
    people_positions,
    plot_fleet_top,
    plot_pairwise_distances,
    time_span,
)
from jaxavoid.fleet.separation import pairwise_approaches
from jaxavoid.output.files import OutputError
from jaxavoid.problem import make_leg, make_obstacles, make_problem, make_room

NAMES = ("A", "B", "C")


def _member(start, end, start_time, name, obstacles=None):
    room = make_room([[5.0, 8.5, 1.0], [9.0, 2.0, 0.2]], [[0.5, 0.5, 1.0], [0.4, 0.4, 0.2]],
                     clearance=0.2, h_max=3.0, pad_to=4)
    leg = make_leg(start, end, 10.0)
    problem = make_problem(room, leg, v_max=2.0, a_max=2.0, obstacles=obstacles)
    return FleetMember(problem, start_time=start_time, radius=0.3, name=name)


def _line(start, end, t0, t1, n=11):
    s = np.linspace(0.0, 1.0, n)[:, None]
    return TimedPath(np.linspace(t0, t1, n), (1 - s) * np.asarray(start) + s * np.asarray(end))


def make_plan() -> FleetPlan:
    """The three-UAV plan of this module (A and B in conflict, C aborted)."""
    person = make_obstacles([[[2.0, 0.5, 0.0], [8.0, -0.3, 0.0], [1.0, 0.0, 0.0]]], [0.5],
                            pad_to=2)
    members = (_member([0, 0, 1], [10, 10, 1], 0.0, "A", person),
               _member([10, 0, 1], [0, 10, 1], 0.5, "B"),
               _member([0, 5, 1.2], [10, 5, 1.2], 1.0, "C"))
    paths = (_line([0, 0, 1], [10, 10, 1], 0.0, 10.0),
             _line([10, 0, 1], [0, 10, 1], 0.5, 10.5),
             members[2].hover())
    required = required_separation(members, 0.2)
    distances = pairwise_approaches(list(paths), hold=True)[0]
    clashes = tuple(conflicts(list(paths), required, hold=True))
    return FleetPlan("priority", members, (None,) * 3, paths, np.array([False, False, True]),
                     distances, required, clashes, ())


@pytest.fixture(scope="module")
def plan() -> FleetPlan:
    return make_plan()


def _legend_texts(fig: Figure) -> list[str]:
    return [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().texts]


def _is_png(path) -> bool:
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plan_fixture_has_a_conflict_and_an_abort(plan):
    assert plan.status == "conflict"
    assert [(i, j) for i, j, _, _ in plan.conflicts] == [(0, 1)]
    assert time_span(plan) == (0.0, 10.5)


def test_people_follow_member_0_polynomials_on_the_fleet_clock(plan):
    pos, safety = people_positions(plan, np.array([0.0, 2.0]))
    assert pos.shape == (1, 2, 3) and safety.tolist() == [0.5]  # the padding slot is left out
    np.testing.assert_allclose(pos[0, 1], [2.0 + 0.5 * 2, 8.0 - 0.3 * 2, 1.0])  # rows: axes


def test_top_view_png_and_legend(plan, tmp_path):
    out = tmp_path / "top.png"
    fig = plot_fleet_top(plan, out)
    assert out.stat().st_size > 1000 and _is_png(out)
    texts = _legend_texts(fig)
    for name in ("A", "B"):
        assert name in texts
    assert "C (aborted)" in texts and "C" not in texts
    assert "people (predicted)" in texts and "closer than required" in texts
    assert any(ax.get_ylabel() == "time (s)" for ax in fig.axes)  # the colorbar
    assert not list(tmp_path.glob(".*"))  # no temporary file left


def test_top_view_svg_and_no_file_without_path(plan, tmp_path):
    out = tmp_path / "top.svg"
    fig = plot_fleet_top(plan, out, title="custom")
    assert out.read_text().lstrip().startswith("<?xml") and fig.axes[0].get_title() == "custom"
    fig = plot_fleet_top(plan)
    assert isinstance(fig, Figure) and fig.axes[0].get_title().startswith("fleet (priority)")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["top.svg"]


def test_pairwise_distances_lines_and_minima(plan, tmp_path):
    out = tmp_path / "d.png"
    fig = plot_pairwise_distances(plan, out, samples=200)
    assert _is_png(out)
    ax = fig.axes[0]
    assert ax.get_ylabel() == "distance (m)"
    lines = {line.get_label(): line for line in ax.get_lines()}
    pairs = ["A–B", "A–C", "B–C"]
    assert len(ax.get_lines()) == 2 * len(pairs)
    names = list(NAMES)
    for label in pairs:
        dist, sep = lines[label], lines[f"_required {label}"]
        assert sep.get_linestyle() == "--" and sep.get_color() == dist.get_color()
        i, j = names.index(label[0]), names.index(label[-1])
        assert sep.get_ydata()[0] == pytest.approx(plan.required[i, j])
        assert np.min(dist.get_ydata()) == pytest.approx(plan.distances[i, j], abs=1e-9)
    dots = [c for c in ax.collections if isinstance(c, PathCollection)]
    assert len(dots) == len(pairs)
    assert sorted(float(d.get_offsets()[0, 1]) for d in dots) == pytest.approx(
        sorted(plan.distances[np.triu_indices(3, 1)]))
    legend = _legend_texts(fig)
    assert legend[:3] == pairs and "required separation" in legend


def test_pairwise_distances_rejects_bad_samples(plan):
    with pytest.raises(FleetError, match="samples"):
        plot_pairwise_distances(plan, samples=1)


def test_gif_written_with_several_frames(plan, tmp_path):
    out = tmp_path / "fleet.gif"
    assert animate_fleet(plan, out, fps=2) == out
    times, _ = animation_times(plan, 2)
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == times.size == 22
        assert im.size == (480, 480)
    assert not list(tmp_path.glob(".*"))


def test_animation_times_cap_and_duration(plan):
    times, fps = animation_times(plan, 10)
    assert times.size == 106 and fps == 10 and times[0] == 0.0 and times[-1] == 10.5
    times, fps = animation_times(plan, 10, duration=2.0)
    assert times.size == 21 and times[-1] == 10.5
    times, fps = animation_times(plan, 100)
    assert times.size == MAX_FRAMES and times.size / fps == pytest.approx(10.5, rel=0.01)
    with pytest.raises(FleetError, match="fps"):
        animation_times(plan, 0)


def test_missing_directory_is_created(plan, tmp_path):
    out = tmp_path / "new" / "deeper" / "top.png"
    plot_fleet_top(plan, out)
    assert _is_png(out)


def test_unwritable_directory_or_wrong_suffix_raise_before_drawing(plan, tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="not a directory"):
        plot_fleet_top(plan, tmp_path / "file" / "top.png")
    with pytest.raises(OutputError, match=r"\.png"):
        plot_pairwise_distances(plan, tmp_path / "d.jpg")
    with pytest.raises(OutputError, match=r"\.gif"):
        animate_fleet(plan, tmp_path / "fleet.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_failed_figure_write_leaves_no_partial_file(plan, tmp_path, monkeypatch):
    out = tmp_path / "top.png"
    out.write_bytes(b"old")

    def broken(self, fname, **kw):
        with open(fname, "wb") as f:
            f.write(b"partial")
        raise RuntimeError("disk full")

    monkeypatch.setattr(Figure, "savefig", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        plot_fleet_top(plan, out)
    assert out.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["top.png"]


def test_failed_gif_write_leaves_no_partial_file(plan, tmp_path, monkeypatch):
    out = tmp_path / "fleet.gif"
    calls, grab = [], PillowWriter.grab_frame

    def broken(self, **kw):  # three frames reach the writer, which then saves them on exit
        calls.append(1)
        if len(calls) > 3:
            raise RuntimeError("interrupted")
        grab(self, **kw)

    monkeypatch.setattr(PillowWriter, "grab_frame", broken)
    with pytest.raises(RuntimeError, match="interrupted"):
        animate_fleet(plan, out, fps=2)
    assert not list(tmp_path.iterdir())


def test_fleet_of_hovers_without_people(tmp_path):
    members = (_member([0, 0, 1], [5, 0, 1], 2.0, ""), _member([0, 3, 1], [5, 3, 1], 2.0, ""))
    paths = tuple(m.hover() for m in members)
    required = required_separation(members, 0.2)
    plan = FleetPlan("jacobi", members, (None,) * 2, paths, np.ones(2, bool),
                     pairwise_approaches(list(paths), hold=True)[0], required, (), ())
    assert time_span(plan) == (2.0, 3.0)
    assert people_positions(plan, np.zeros(4))[0].shape == (0, 4, 3)
    assert set(_legend_texts(plot_fleet_top(plan))) >= {"UAV 0 (aborted)", "UAV 1 (aborted)"}
    assert len(plot_pairwise_distances(plan).axes[0].get_lines()) == 2
    animate_fleet(plan, tmp_path / "hover.gif", fps=3)
    with Image.open(tmp_path / "hover.gif") as im:
        assert im.n_frames == 4
