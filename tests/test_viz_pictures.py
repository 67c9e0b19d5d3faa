"""Layout pictures, animations, snapshots and the HTML viewer make real files that show the recorded data.

The pictures are checked by their pixels (the nest is red where the walls' centre is, every resource is a
black dot where the world layer put it) and the viewer's script is run under node against stub DOM objects,
so its replay logic is compared with ``Trajectory.items_alive_at`` / ``pheromones_at`` frame by frame.
With four dynamic depots (docs/mpfa.md, "Nests" and "Dynamic depots") every picture draws each nest where
the trajectory has it in that frame, and each depot's track so far; one nest is drawn as before.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import re
import subprocess
import sys

import numpy as np
import pytest
from matplotlib.colors import to_rgba
from PIL import Image

from llmforage.config.presets import paper_cell
from llmforage.engine.sim import Simulation
from llmforage.engine.trajectory import Trajectory
from llmforage.policies.cpfa import CPFAPolicy
from llmforage.viz import animate as anim
from llmforage.viz.html import viewer_data, write_viewer
from llmforage.viz.layout import draw_layout, initial_layout, plot_layout, plot_layouts
from llmforage.viz.scene import NEST_COLOUR, NestArtists, RecordedNests, config_nests, new_figure
from llmforage.viz.snapshots import frame_at_or_after, nearest_nest, snapshot_strip, trip_moments, trip_view
from needs import need_program
from nests_data import four_depots, record_four_depots

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SEED = 3


@pytest.fixture(scope="module")
def traj():
    # Two trials of different team sizes, so trial 1 has padded robot slots the pictures must skip.
    cfgs = [
        paper_cell(6, 6.0, "clustered", duration=60.0),
        paper_cell(4, 6.0, "random", duration=60.0),
    ]
    sim = Simulation(cfgs, [SEED, SEED + 1], record_every=10)
    sim.run(CPFAPolicy())
    return sim.trajectory()


@pytest.fixture(scope="module")
def depots() -> Trajectory:
    """One trial of four dynamic depots, a frame a second for 240 s (tests/nests_data.py)."""
    traj = record_four_depots()
    moved = np.hypot(*(traj.nest_positions(0, -1) - traj.nest_positions(0, 0)).T)
    assert (moved > 0.2).all(), moved  # every depot moved: a track to draw
    return traj


def _rgb(path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB")).astype(int)


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    idx = np.flatnonzero(mask)
    if not len(idx):
        return []
    breaks = np.flatnonzero(np.diff(idx) > 1)
    starts = np.r_[idx[0], idx[breaks + 1]]
    ends = np.r_[idx[breaks], idx[-1]]
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def _wall_frame(img: np.ndarray) -> tuple[float, float, float]:
    """Centre (x, y) in pixels and pixels per metre-side of the one dark square in a layout picture."""
    dark = (img < 90).all(axis=2) & (img > 15).any(axis=2)  # the wall grey, not pure-black resources
    cols = _runs(dark.sum(axis=0) > 0.4 * img.shape[0])
    rows = _runs(dark.sum(axis=1) > 0.4 * img.shape[1])
    assert len(cols) == 2 and len(rows) == 2, (cols, rows)
    left, right = (sum(c) / 2 for c in cols)
    top, bottom = (sum(r) / 2 for r in rows)
    assert abs((right - left) - (bottom - top)) <= 2  # square
    return (left + right) / 2, (top + bottom) / 2, right - left


# --- layout ----------------------------------------------------------------------------------------


@pytest.mark.parametrize("distribution", ["clustered", "powerlaw", "random"])
def test_initial_layout_is_the_trials_layout(distribution):
    cfg = paper_cell(6, 8.0, distribution, duration=1.0)
    layout = initial_layout(cfg, 11)
    sim = Simulation(cfg, [11])
    np.testing.assert_array_equal(layout.items, sim.layouts[0])
    assert layout.poses.shape == (6, 3)
    assert not np.array_equal(initial_layout(cfg, 12).items, layout.items)


@pytest.mark.parametrize("distribution", ["clustered", "random"])
def test_layout_png_has_red_nest_at_centre_and_black_resources_where_placed(tmp_path, distribution):
    cfg = paper_cell(4, 6.0, distribution)
    path = plot_layout(cfg, 5, tmp_path / "layout.png")
    assert path.read_bytes()[:8] == PNG_MAGIC
    img = _rgb(path)
    cx, cy, side = _wall_frame(img)
    ppm = side / cfg.arena.size

    red = (img[..., 0] > 180) & (img[..., 1] < 80) & (img[..., 2] < 80)
    ys, xs = np.nonzero(red)
    assert abs(xs.mean() - cx) < 2 and abs(ys.mean() - cy) < 2
    nest_px = cfg.preset.nest_radius * ppm
    # The robots start on a grid in the nest and hide part of it.
    poses = initial_layout(cfg, 5).poses
    assert np.hypot(poses[:, 0], poses[:, 1]).max() + cfg.preset.radius < cfg.preset.nest_radius
    hidden = len(poses) * math.pi * (cfg.preset.radius * ppm) ** 2
    assert red.sum() == pytest.approx(math.pi * nest_px**2 - hidden, rel=0.2)
    assert np.hypot(xs - cx, ys - cy).max() < nest_px + 2

    items = initial_layout(cfg, 5).items
    px = np.round(cx + items[:, 0] * ppm).astype(int)
    py = np.round(cy - items[:, 1] * ppm).astype(int)
    black = (img < 20).all(axis=2)
    assert black[py, px].mean() >= 0.97
    inside = black[
        int(cy - side / 2) + 4 : int(cy + side / 2) - 4, int(cx - side / 2) + 4 : int(cx + side / 2) - 4
    ]
    per_item = inside.sum() / len(items)
    assert 0.5 * math.pi * (0.04 * ppm) ** 2 < per_item < 2.0 * math.pi * (0.04 * ppm) ** 2


def test_plot_layouts_one_panel_per_distribution(tmp_path):
    cfgs = {d: paper_cell(6, 8.0, d) for d in ("random", "clustered", "powerlaw")}
    path = plot_layouts(cfgs, 7, tmp_path / "layouts.png")
    img = _rgb(path)
    assert img.shape[1] > 2.5 * img.shape[0]
    red = (img[..., 0] > 180) & (img[..., 1] < 80) & (img[..., 2] < 80)
    # one red nest per panel (the robots standing in it split it into pieces a few pixels apart)
    runs = _runs(red.any(axis=0))
    panels = 1 + sum(1 for (_, end), (start, _) in itertools.pairwise(runs) if start - end > 20)
    assert panels == 3
    with pytest.raises(ValueError, match="distribution"):
        plot_layouts({"clustered": paper_cell(6, 8.0, "random")}, 7, tmp_path / "bad.png")


# --- animation and snapshots -----------------------------------------------------------------------


def test_frame_indices_downsample_and_cap():
    assert len(anim.frame_indices(61)) == 61
    np.testing.assert_array_equal(anim.frame_indices(61, 3), np.arange(0, 61, 3))
    capped = anim.frame_indices(61, 1, max_frames=10)
    assert len(capped) <= 10 and capped[0] == 0 and capped[-1] >= 61 - math.ceil(61 / 10)
    assert len(anim.frame_indices(61, 5, max_frames=100)) == 13
    with pytest.raises(ValueError):
        anim.frame_indices(61, 0)


@pytest.mark.parametrize(("trial", "every", "max_frames"), [(0, 3, None), (1, 1, 10)])
def test_gif_has_the_requested_frames(tmp_path, traj, trial, every, max_frames):
    path = anim.animate(traj, trial, tmp_path / "trial.gif", fps=10, every=every, max_frames=max_frames)
    assert path.read_bytes()[:6] == b"GIF89a"
    with Image.open(path) as gif:
        assert gif.n_frames == len(anim.frame_indices(traj.poses.shape[0], every, max_frames))
        assert gif.info["duration"] == 100
        assert gif.info.get("loop") == 0


@pytest.mark.parametrize(("kind", "frames"), [("traj", [0, 30, 60]), ("depots", [0, 60, 120, 240])])
def test_blitted_frame_equals_a_full_redraw(request, kind, frames):
    """Also with four dynamic depots, whose nests and tracks move frame to frame over the background."""
    traj = request.getfixturevalue(kind)
    fig, scene = anim._scene_figure(traj, 0, 20.0, 60)
    blitted = list(anim._render_frames(fig, scene, np.array(frames)))
    for frame, picture in zip(frames, blitted, strict=True):
        fig2, scene2 = anim._scene_figure(traj, 0, 20.0, 60)
        scene2.update(int(frame))
        fig2.canvas.draw()
        full = np.asarray(fig2.canvas.buffer_rgba())[..., :3]
        assert np.abs(full.astype(int) - picture.astype(int)).mean() < 0.5, frame


def test_snapshot_shows_picked_up_resources_gone(tmp_path, traj):
    start = anim.snapshot(traj, 0, 0.0, tmp_path / "t0.png")
    end = anim.snapshot(traj, 0, 60.0, tmp_path / "t60.png")
    assert start.read_bytes()[:8] == PNG_MAGIC
    alive_end = int(traj.items_alive_at(0, 60.0).sum())
    assert alive_end < len(traj.items[0])  # the trial did pick some up
    black0 = (_rgb(start) < 20).all(axis=2).sum()
    black1 = (_rgb(end) < 20).all(axis=2).sum()
    assert black1 < black0


def test_animation_errors(tmp_path, traj, monkeypatch):
    with pytest.raises(ValueError, match="not supported"):
        anim.animate(traj, 0, tmp_path / "a.avi")
    with pytest.raises(ValueError, match="trial"):
        anim.animate(traj, 2, tmp_path / "a.gif")
    monkeypatch.setattr(anim.shutil, "which", lambda name: None)
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    with pytest.raises(anim.MissingFFmpegError, match="ffmpeg"):
        anim.animate(traj, 0, tmp_path / "a.mp4")
    assert not (tmp_path / "a.mp4").exists()


def test_animate_reads_a_saved_trajectory(tmp_path, traj):
    saved = traj.save(tmp_path / "traj.npz")
    path = anim.animate(saved, 0, tmp_path / "from_file.gif", every=20)
    with Image.open(path) as gif:
        assert gif.n_frames == 4


def _have_ffmpeg() -> bool:
    try:
        anim._ffmpeg()
    except anim.MissingFFmpegError:
        return False
    return True


@pytest.mark.skipif(not _have_ffmpeg(), reason="no ffmpeg and no imageio-ffmpeg")
def test_mp4_has_its_frames_size_and_moving_content(tmp_path, traj):
    import imageio_ffmpeg

    path = anim.animate(traj, 0, tmp_path / "trial.mp4", fps=10, every=4, dpi=50)
    assert path.read_bytes()[4:8] == b"ftyp"
    frames = imageio_ffmpeg.read_frames(str(path))
    meta = next(frames)
    pictures = [np.frombuffer(f, dtype=np.uint8) for f in frames]
    assert len(pictures) == len(anim.frame_indices(traj.poses.shape[0], 4))
    assert tuple(meta["size"]) == (380, 280)  # 7.6 x 5.6 in at 50 dpi, both sides even already
    assert meta["fps"] == pytest.approx(10)
    moving = [np.abs(a.astype(int) - b.astype(int)).mean() > 0.05 for a, b in itertools.pairwise(pictures)]
    assert sum(moving) >= 0.8 * len(moving)


# --- HTML viewer -----------------------------------------------------------------------------------


def _page_data(text: str) -> dict:
    match = re.search(r'<script type="application/json" id="trajectory">(.*?)</script>', text, re.S)
    assert match
    return json.loads(match.group(1))


def test_viewer_is_self_contained_and_holds_the_trajectory(tmp_path, traj):
    path = write_viewer(traj, 1, tmp_path / "view.html", title="<b>trial</b>")
    text = path.read_text(encoding="utf-8")
    assert text.startswith("<!DOCTYPE html>")
    assert not re.search(r"https?://", text, re.I)
    assert "<script src" not in text and "<link" not in text
    assert "&lt;b&gt;trial&lt;/b&gt;" in text
    data = _page_data(text)
    assert data["frames"] == traj.poses.shape[0] and data["robots"] == 4
    assert len(data["x"]) == data["frames"] * 4
    np.testing.assert_allclose(np.array(data["items"]).reshape(-1, 2) / 1000, traj.items[1], atol=6e-4)
    picked = np.array(data["picked"])
    for t in data["times"]:
        alive = (picked < 0) | (picked > t + 1e-9)
        np.testing.assert_array_equal(alive, traj.items_alive_at(1, t))


def test_viewer_downsamples(traj):
    data = viewer_data(traj, 0, every=4)
    assert data["frames"] == len(anim.frame_indices(traj.poses.shape[0], 4))
    assert data["frame_dt"] == pytest.approx(4 * traj.dt * traj.record_every)
    assert viewer_data(traj, 0, max_frames=7)["frames"] <= 7


_HARNESS = r"""
const fs = require("fs");
const page = fs.readFileSync(process.argv[2], "utf8");
const json = page.match(/<script type="application\/json" id="trajectory">([\s\S]*?)<\/script>/)[1];
const code = page.match(/<script>\n([\s\S]*?)<\/script>/)[1];
let draws = 0;
const ctx = new Proxy({}, {
  get(target, name) { return name in target ? target[name] : () => { draws++; }; },
  set(target, name, value) { target[name] = value; return true; },
});
const elements = {};
function element(id) {
  return { id, width: 640, height: 640, value: "30", style: {}, textContent: id === "trajectory" ? json : "",
           getContext: () => ctx, addEventListener() {}, appendChild() {} };
}
globalThis.document = {
  getElementById: (id) => (elements[id] = elements[id] || element(id)),
  createElement: (tag) => element(tag), createTextNode: (t) => ({ t }), addEventListener() {},
};
globalThis.requestAnimationFrame = () => 0;
eval(code);
const V = globalThis.llmforageViewer;
const out = { alive: [], pheromones: [], nests: [] };
for (let i = 0; i < V.data.frames; i++) {
  V.render(i);
  out.alive.push(V.aliveItems(i).length);
  out.pheromones.push(V.activePheromones(i).length);
  out.nests.push(V.nestsAt(i));
}
out.info = elements.info.textContent;
out.draws = draws;
console.log(JSON.stringify(out));
"""


@pytest.mark.parametrize("kind", ["one nest", "four depots"])
def test_viewer_script_replays_like_the_trajectory(tmp_path, request, kind):
    traj = request.getfixturevalue("traj" if kind == "one nest" else "depots")
    path = write_viewer(traj, 0, tmp_path / "view.html", every=2)
    harness = tmp_path / "harness.js"
    harness.write_text(_HARNESS)
    node = need_program("node", "the viewer's JavaScript runs in it (make test installs Debian's nodejs)")
    done = subprocess.run([node, str(harness), str(path)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    frames = anim.frame_indices(traj.poses.shape[0], 2)
    times = traj.frame_times[frames]
    assert out["alive"] == [int(traj.items_alive_at(0, t).sum()) for t in times]
    assert out["pheromones"] == [len(traj.pheromones_at(0, t)) for t in times]
    nests = np.array(out["nests"], dtype=float) / 1000  # mm
    np.testing.assert_allclose(nests, traj.nest_positions(0)[frames], atol=6e-4)
    assert f"deposited {int(traj.deposited[frames[-1], 0])}" in out["info"]
    assert out["draws"] > 0


# --- several nests and dynamic depots ----------------------------------------------------------------


def _red_around(img: np.ndarray, centre_px, radius_px: float) -> float:
    """The fraction of the disk of ``radius_px`` pixels at ``centre_px`` that is the nest's red."""
    red = (img[..., 0] > 180) & (img[..., 1] < 80) & (img[..., 2] < 80)
    yy, xx = np.mgrid[: img.shape[0], : img.shape[1]]
    inside = np.hypot(xx - centre_px[0], yy - centre_px[1]) < radius_px
    return float(red[inside].mean())


def _pixels(ax, fig, xy: np.ndarray) -> np.ndarray:
    """(N, 2) image pixels (x right, y down) of data points on ``ax``."""
    disp = ax.transData.transform(np.asarray(xy, dtype=float).reshape(-1, 2))
    return np.stack([disp[:, 0], fig.bbox.height - disp[:, 1]], axis=1)


def test_layout_draws_every_configured_nest_numbered_with_its_arrival_ring(tmp_path):
    cfg = four_depots()
    layout = initial_layout(cfg, 5)
    centres = np.asarray(cfg.nests.centres(cfg.arena.size))
    np.testing.assert_array_equal(layout.nests.positions, centres)
    assert layout.nests.radius == cfg.preset.nest_radius
    assert layout.nests.arrival == pytest.approx(2.0 * cfg.preset.nest_radius)
    assert layout.nests.labels == ["0", "1", "2", "3"] and layout.nests.tracks == ()
    # the start poses are the trial's: the nests' start boxes, from the trial's start stream
    sim = Simulation(cfg, [5])
    started = np.stack([sim.robots[f][0, : cfg.trial.robots] for f in ("x", "y", "th")], axis=1)
    np.testing.assert_allclose(layout.poses, started)

    fig = new_figure(5.0, 5.0, 100)
    ax = fig.add_axes((0, 0, 1, 1))
    drawn = draw_layout(ax, layout)
    np.testing.assert_allclose(drawn.centres(), centres)
    assert [ring.radius for ring in drawn.rings] == [layout.nests.arrival] * 4
    assert [label.get_text() for label in drawn.labels] == ["0", "1", "2", "3"]
    fig.canvas.draw()
    img = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)
    ppm = fig.bbox.width / np.ptp(ax.get_xlim())
    for px in _pixels(ax, fig, centres):
        assert _red_around(img, px, 0.8 * cfg.preset.nest_radius * ppm) > 0.5

    # the PNG: four red blobs at the nests, none at the centre
    path = plot_layout(cfg, 5, tmp_path / "layout.png")
    png = _rgb(path)
    red = (png[..., 0] > 180) & (png[..., 1] < 80) & (png[..., 2] < 80)
    cols = _runs(red.any(axis=0))
    rows = _runs(red.any(axis=1))
    assert len(cols) == 2 and len(rows) == 2, (cols, rows)  # two columns and two rows of nests


def test_one_nest_layout_draws_one_plain_nest_at_the_origin():
    cfg = paper_cell(6, 8.0, "random")
    view = initial_layout(cfg, 5).nests
    np.testing.assert_array_equal(view.positions, [[0.0, 0.0]])
    assert view.arrival == 0.0 and view.labels == [] and view.tracks == ()
    fig = new_figure(4.0, 4.0, 60)
    drawn = draw_layout(fig.add_axes((0, 0, 1, 1)), initial_layout(cfg, 5))
    assert len(drawn.disks) == 1 and not drawn.rings and not drawn.labels
    assert drawn.disks[0].radius == cfg.preset.nest_radius
    np.testing.assert_array_equal(drawn.centres(), [[0.0, 0.0]])
    assert config_nests(cfg).positions.shape == (1, 2)


def test_recorded_nests_are_the_trajectorys_in_every_frame(depots):
    nests = RecordedNests.of(depots, 0)
    assert nests.dynamic and nests.arrival == pytest.approx(2.0 * depots.nest_radius)
    last = depots.poses.shape[0] - 1
    for frame in (0, 1, last // 2, last):
        view = nests.at(frame)
        np.testing.assert_array_equal(view.positions, depots.nest_positions(0, frame))
        assert len(view.tracks) == 4
        for k, track in enumerate(view.tracks):
            np.testing.assert_array_equal(track, depots.nest_positions(0)[: frame + 1, k])


def test_animation_scene_draws_each_depot_where_it_is_and_its_track(depots):
    fig, scene = anim._scene_figure(depots, 0, 20.0, 80)
    assert all(a in scene.artists() for a in scene.nest_art.artists())  # moved by every update
    last = depots.poses.shape[0] - 1
    ppm = fig.bbox.width * 0.68 / np.ptp(scene.ax.get_xlim())
    for frame in (0, last // 3, last):
        scene.update(frame)
        at = depots.nest_positions(0, frame)
        np.testing.assert_allclose(scene.nest_art.centres(), at)
        np.testing.assert_allclose([ring.center for ring in scene.nest_art.rings], at)
        segments = scene.nest_art.track_art.get_segments()
        if frame == 0:
            assert segments == []
        else:
            np.testing.assert_allclose(
                np.stack(segments), depots.nest_positions(0)[: frame + 1].swapaxes(0, 1)
            )
        fig.canvas.draw()
        img = np.asarray(fig.canvas.buffer_rgba())[..., :3].astype(int)
        for k, px in enumerate(_pixels(scene.ax, fig, at)):
            assert _red_around(img, px, 0.8 * depots.nest_radius * ppm) > 0.3, (frame, k)
    # the last frame's legend names the depots' tracks and the arrival zone
    texts = [t.get_text() for legend in fig.legends for t in legend.get_texts()]
    assert "depot track" in texts and "arrival zone" in texts and "nest (its number)" in texts


def test_every_picture_kind_renders_four_depots(tmp_path, depots):
    saved = depots.save(tmp_path / "depots.npz")
    gif = anim.animate(saved, 0, tmp_path / "depots.gif", every=40)
    with Image.open(gif) as img:
        assert img.n_frames == len(anim.frame_indices(depots.poses.shape[0], 40))
    assert anim.snapshot(depots, 0, 120.0, tmp_path / "t120.png").read_bytes()[:8] == PNG_MAGIC
    robot, moments = trip_moments(depots, 0)
    strip = snapshot_strip(depots, 0, tmp_path / "strip.png", dpi=50)
    assert strip.read_bytes()[:8] == PNG_MAGIC
    # the strip frames the nest the robot delivers to, not the arena's centre
    deposit = frame_at_or_after(depots, moments[1].shown_at)
    nest = nearest_nest(depots, 0, robot, deposit)
    served = depots.nest_positions(0, deposit)
    assert any(np.array_equal(nest, n) for n in served)
    cx, cy, side = trip_view(depots, 0, robot, [deposit], tuple(nest))
    assert (
        abs(nest[0] - cx) + depots.nest_radius <= side / 2
        and abs(nest[1] - cy) + depots.nest_radius <= side / 2
    )
    data = viewer_data(depots, 0, every=3)
    frames = anim.frame_indices(depots.poses.shape[0], 3)
    assert data["nests"]["count"] == 4 and data["nests"]["dynamic"]
    assert data["nests"]["arrival_radius"] == pytest.approx(2.0 * depots.nest_radius)
    xy = np.stack([data["nests"]["x"], data["nests"]["y"]], axis=1).reshape(len(frames), 4, 2) / 1000
    np.testing.assert_allclose(xy, depots.nest_positions(0)[frames], atol=6e-4)
    assert write_viewer(depots, 0, tmp_path / "depots.html").stat().st_size > 0


def test_a_recording_from_before_several_nests_is_one_nest_at_the_origin(tmp_path, traj):
    old = dataclasses.replace(traj, nests=None, n_nests=None)
    saved = Trajectory.load(old.save(tmp_path / "old.npz"))
    assert saved.nests is None
    nests = RecordedNests.of(saved, 0)
    assert not nests.dynamic and nests.arrival == 0.0
    np.testing.assert_array_equal(nests.at(5).positions, [[0.0, 0.0]])
    data = viewer_data(saved, 0)
    assert data["nests"]["count"] == 1 and set(data["nests"]["x"]) == {0} and not data["nests"]["dynamic"]
    # the picture is the one of the same recording with its (central) nest recorded
    pictures = []
    for recording in (saved, traj):
        fig, scene = anim._scene_figure(recording, 0, 20.0, 50)
        assert not any(a in scene.artists() for a in scene.nest_art.artists())  # static: the background
        scene.update(30)
        fig.canvas.draw()
        pictures.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
        np.testing.assert_array_equal(scene.nest_art.centres(), [[0.0, 0.0]])
    np.testing.assert_array_equal(pictures[0], pictures[1])


def test_nest_artists_move_with_the_view():
    fig = new_figure(3.0, 3.0, 50)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_xlim(-3, 3)
    ax.set_ylim(-3, 3)
    start = RecordedNests(np.array([[[1.0, 1.0], [-1.0, -1.0]], [[1.2, 0.9], [-1.0, -1.1]]]), 0.25, 0.5, True)
    drawn = NestArtists(ax, start.at(0))
    labels = [label.get_position() for label in drawn.labels]
    drawn.update(start.at(1))
    np.testing.assert_allclose(drawn.centres(), [[1.2, 0.9], [-1.0, -1.1]])
    moved = np.array([label.get_position() for label in drawn.labels]) - np.array(labels)
    np.testing.assert_allclose(moved, [[0.2, -0.1], [0.0, -0.1]])
    np.testing.assert_allclose(drawn.track_art.get_segments()[0], [[1.0, 1.0], [1.2, 0.9]])
    assert all(label.get_clip_on() for label in drawn.labels)
    assert drawn.disks[0].get_facecolor() == pytest.approx(to_rgba(NEST_COLOUR))
