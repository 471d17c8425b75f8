"""The room-model figure: projected occupancy codes, the colours in the PNG, inputs checked."""

from __future__ import annotations

import time

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.collections import PatchCollection
from PIL import Image

from jaxavoid.errors import ScanError
from jaxavoid.scan.model_figure import (
    MAX_LABELS,
    STATE_COLOURS,
    band_volumes,
    band_weights,
    default_title,
    occupancy_views,
    plot_room_model,
    room_model_figure,
)
from jaxavoid.scan.occupancy import FREE, OCCUPIED, UNKNOWN, Occupancy
from jaxavoid.world.scenario import Prism, RoomSpec

U, F, X = UNKNOWN, FREE, OCCUPIED  # short names for the hand-written grids (X: occupied)


def rgb(colour: str) -> np.ndarray:
    return np.array([int(colour[i:i + 2], 16) for i in (1, 3, 5)])


def striped_grid() -> Occupancy:
    """x in [0, 2) FREE, [2, 4) UNKNOWN, [4, 6) OCCUPIED; y in [0, 4), z in [0, 3); 1 m voxels."""
    state = np.full((6, 4, 3), FREE, np.uint8)
    state[2:4] = UNKNOWN
    state[4:6] = OCCUPIED
    return Occupancy(state=state, origin=np.zeros(3), voxel=1.0)


def hand_room(h_max: float = 2.5) -> RoomSpec:
    """Two walls at the grid's x ends, an object, an unknown prism and a beam above the grid."""
    return RoomSpec(h_max=h_max, clearance=0.3, prisms=(
        Prism("wall_w", (-0.2, 2.0, 1.5), (0.1, 2.0, 1.5), "wall", 0.9),
        Prism("wall_e", (6.2, 2.0, 1.5), (0.1, 2.0, 1.5), "wall", 0.95),
        Prism("box", (1.0, 3.2, 0.4), (0.3, 0.3, 0.4), "object", 0.82),
        Prism("unseen", (3.0, 3.2, 0.5), (0.4, 0.3, 0.5), "unknown", 0.0),
        Prism("beam_1", (3.0, 2.0, 3.4), (3.0, 0.15, 0.15), "beam", None),
    ))


# --------------------------------------------------------------------- projected state codes


def test_occupancy_views_on_a_hand_made_grid():
    state = np.full((4, 3, 6), FREE, np.uint8)  # 0.5 m voxels, z from 0 to 3 m
    state[1, 1, 5] = OCCUPIED  # above the band: not in the top view
    state[2, 1, 1] = UNKNOWN
    state[2, 1, 2] = OCCUPIED  # occupied wins over unknown in the same column
    state[3, 2, 0] = UNKNOWN
    state[0, 0, 4] = UNKNOWN  # above the band
    state[0, 2, 3] = OCCUPIED  # layer 3 (1.5..2 m) is in the band
    occ = Occupancy(state=state, origin=np.zeros(3), voxel=0.5)
    top, side = occupancy_views(occ, 2.0)
    assert top.shape == (4, 3) and side.shape == (4, 6)
    np.testing.assert_array_equal(top, [[F, F, X],
                                        [F, F, F],
                                        [F, X, F],
                                        [F, F, U]])
    np.testing.assert_array_equal(side, [[F, F, F, X, U, F],
                                         [F, F, F, F, F, X],
                                         [F, U, X, F, F, F],
                                         [U, F, F, F, F, F]])
    top_all, _ = occupancy_views(occ, None)  # every layer
    np.testing.assert_array_equal(top_all, [[U, F, X], [F, X, F], [F, X, F], [F, F, U]])
    top_low, _ = occupancy_views(occ, 1.5)  # layer 3 starts at 1.5 m: out
    assert top_low[0, 2] == FREE


def test_band_layers_and_volumes():
    state = np.full((2, 2, 6), UNKNOWN, np.uint8)
    state[:, :, 2:] = FREE
    occ = Occupancy(state=state, origin=np.array([0.0, 0.0, -0.5]), voxel=0.5)  # z -0.5..2.5
    np.testing.assert_allclose(band_weights(occ, 1.25), [0, 1, 1, 0.5, 0, 0])
    np.testing.assert_allclose(band_weights(occ, None), np.ones(6))
    unknown, total = band_volumes(occ, 1.25)  # layer 1 (0..0.5 m) unknown; 1.25 m of 2 x 2 cells
    assert unknown == pytest.approx(4 * 0.125)
    assert total == pytest.approx(1.0 * 1.25)
    top, _ = occupancy_views(occ, 1.25)
    assert np.all(top == UNKNOWN)  # layer 1 is in the band; layer 0 (below the floor) is not
    above = Occupancy(state=state, origin=np.array([0.0, 0.0, 5.0]), voxel=0.5)
    assert np.all(occupancy_views(above, 2.0)[0] == UNKNOWN)  # no layer in the band


def test_default_title_counts_and_unknown_volume():
    occ = striped_grid()
    title = default_title(hand_room(), occ, 2.0)
    assert title.startswith("room model: 2 walls, 1 object, 1 unknown prism, 1 beam")
    assert "unknown space 16.0 m^3 of 48.0 m^3 inside the band" in title  # 2 x 4 x 2 of 6 x 4 x 2
    no_grid = default_title(hand_room(), None, 2.0)
    assert "unknown prisms 0.5 m^3" in no_grid  # 0.8 x 0.6 x 1.0 m
    assert "no occupancy grid" in no_grid


# ------------------------------------------------------------------------------- the picture


def pixel(fig, ax, xy) -> np.ndarray:
    """RGB of the figure's canvas at data point ``xy`` of ``ax``."""
    img = np.asarray(fig.canvas.buffer_rgba())
    x, y = ax.transData.transform(xy)
    return img[int(img.shape[0] - y), int(x), :3].astype(int)


def test_state_colours_at_their_places():
    occ = striped_grid()
    fig = room_model_figure(hand_room(), occupancy=occ, band=2.0,
                            origins=np.array([[1.0, 1.0, 1.2]]))
    try:
        fig.canvas.draw()
        top, side = fig.axes[0], fig.axes[1]
        assert (top.get_label(), side.get_label()) == ("top", "side")
        assert top.get_aspect() == 1.0 and side.get_aspect() == 1.0
        for x, state in ((1.0, FREE), (3.0, UNKNOWN), (5.0, OCCUPIED)):
            want = rgb(STATE_COLOURS[state])
            assert np.abs(pixel(fig, top, (x, 0.5)) - want).max() <= 2, (x, state)
            assert np.abs(pixel(fig, side, (x, 1.5)) - want).max() <= 2, (x, state)
        legend = [t.get_text() for t in top.get_legend().get_texts()]
        assert legend[:3] == ["free", "unknown (unseen)", "occupied"]
        assert {"wall prism", "object prism", "unknown prism", "beam prism", "stations"} \
            <= set(legend)
        assert "column prism" not in legend  # kinds absent from the room are not listed
        texts = [t.get_text() for t in top.texts]
        assert "object 0.82" in texts and "unknown 0.00" in texts and "station 0" in texts
        dashed = [c for c in top.collections if isinstance(c, PatchCollection)]
        assert len(dashed) == 1 and len(dashed[0].get_paths()) == 5
        assert any(line.get_linestyle() == "--" and line.get_ydata()[0] == 2.5
                   for line in side.get_lines())  # h_max
    finally:
        plt.close(fig)


def test_png_written_with_the_three_colours(tmp_path):
    open_before = set(plt.get_fignums())  # figures other tests of this worker left open
    path = tmp_path / "model.png"
    rng = np.random.default_rng(0)
    points = rng.uniform([0, 0, 0], [6, 4, 3], (30_000, 3))
    plot_room_model(hand_room(), path, occupancy=striped_grid(), points=points,
                    origins=[[1.0, 1.0, 1.2], [5.0, 3.0, 1.2]])
    with Image.open(path) as im:
        assert im.format == "PNG"
        w, h = im.size
        img = np.asarray(im.convert("RGB")).astype(int)
    assert 600 <= w <= 3000 and 400 <= h <= 3000
    for state, colour in STATE_COLOURS.items():
        hits = np.all(np.abs(img - rgb(colour)) <= 2, axis=2).sum()
        assert hits > 50_000, (state, hits)  # each stripe covers ~200k pixels
    assert set(plt.get_fignums()) == open_before  # its own figure closed after saving


def test_without_occupancy_and_with_no_prisms(tmp_path):
    path = tmp_path / "prisms_only.png"
    plot_room_model(hand_room(), path, title="hand room")
    with Image.open(path) as im:
        assert im.format == "PNG" and im.size[0] > 400
        img = np.asarray(im.convert("RGB")).astype(int)
    unknown = np.all(np.abs(img - rgb(STATE_COLOURS[UNKNOWN])) <= 2, axis=2).sum()
    occupied = np.all(np.abs(img - rgb(STATE_COLOURS[OCCUPIED])) <= 2, axis=2).sum()
    assert unknown < 50 and occupied < 2000  # no occupancy image (only dark text's edges)
    empty = RoomSpec(h_max=2.0, clearance=0.3, prisms=())
    plot_room_model(empty, tmp_path / "empty.png")
    plot_room_model(empty, tmp_path / "points.png", points=np.zeros((0, 3)),
                    origins=np.array([0.0, 0.0, 1.0]))
    assert (tmp_path / "empty.png").stat().st_size > 1000
    assert (tmp_path / "points.png").stat().st_size > 1000


def many_prisms(n: int, rng) -> RoomSpec:
    kinds = ("wall", "object", "unknown", "column", "slab", "beam", "door", "stair")
    centers = rng.uniform([0, 0, 0], [30, 25, 3], (n, 3))
    halves = rng.uniform(0.02, 1.2, (n, 3))
    return RoomSpec(h_max=3.0, clearance=0.3, prisms=tuple(
        Prism(f"p{i}", tuple(c), tuple(h), kinds[i % len(kinds)], float(rng.uniform()))
        for i, (c, h) in enumerate(zip(centers, halves))))


def test_labels_capped_and_counted():
    rng = np.random.default_rng(1)
    room = many_prisms(300, rng)
    fig = room_model_figure(room)
    try:
        top = fig.axes[0]
        labels = [t for t in top.texts if not t.get_text().startswith("station")]
        assert len(labels) == MAX_LABELS
        caption = fig.get_supxlabel()
        assert caption.startswith(f"{300 - MAX_LABELS} small prisms not labelled")
        coll = [c for c in top.collections if isinstance(c, PatchCollection)]
        assert len(coll) == 1 and len(coll[0].get_paths()) == 300
        assert len(top.patches) == 0  # one collection, not an artist per prism
    finally:
        plt.close(fig)


def test_big_grid_and_hundreds_of_prisms_are_fast(tmp_path):
    rng = np.random.default_rng(2)
    room = many_prisms(400, rng)
    state = np.full((300, 250, 60), FREE, np.uint8)
    state[50:120, 40:90] = UNKNOWN
    state[150:200, 100:150, 5:40] = OCCUPIED
    occ = Occupancy(state=state, origin=np.array([-0.5, -0.5, -0.5]), voxel=0.1)
    points = rng.uniform([0, 0, 0], [30, 25, 3], (500_000, 3))
    plot_room_model(room, tmp_path / "warm.png")  # the first figure pays matplotlib's start-up
    t0 = time.perf_counter()
    plot_room_model(room, tmp_path / "big.png", occupancy=occ, points=points,
                    origins=rng.uniform(0, 10, (5, 3)))
    elapsed = time.perf_counter() - t0
    assert elapsed < 8.0, elapsed  # ~1.3 s alone; generous for a loaded test machine
    assert (tmp_path / "big.png").stat().st_size > 10_000


# ---------------------------------------------------------------------------- inputs checked


@pytest.mark.parametrize("name", ["model.jpg", "model", "model.png.txt", "model.svg"])
def test_a_path_not_ending_in_png_is_refused(tmp_path, name):
    path = tmp_path / name
    with pytest.raises(ScanError, match="path = ") as info:
        plot_room_model(hand_room(), path)
    assert str(path) in str(info.value)
    assert repr(path.suffix) in str(info.value)
    assert not path.exists()


def test_bad_inputs_are_refused(tmp_path):
    open_before = set(plt.get_fignums())
    with pytest.raises(ScanError, match="band = "):
        plot_room_model(hand_room(), tmp_path / "a.png", band=0.0)
    with pytest.raises(ScanError, match="points = "):
        plot_room_model(hand_room(), tmp_path / "b.png", points=np.zeros((5, 2)))
    flat = Occupancy(state=np.zeros((3, 3), np.uint8), origin=np.zeros(3), voxel=0.1)
    with pytest.raises(ScanError, match="occupancy.state = "):
        plot_room_model(hand_room(), tmp_path / "c.png", occupancy=flat)
    assert set(plt.get_fignums()) == open_before
