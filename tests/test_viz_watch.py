"""Watching a recorded run: decisions placed by trial seed, animations (GIF, MP4) and snapshot strips that
show them, the viewer's decision data and its escaping, and the ``animate``, ``snapshots`` and ``view``
commands with their refusals (exit code 2, nothing written).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import re
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image, ImageChops
from typer.testing import CliRunner

from llmforage.cli import app
from llmforage.decisions.log import load_decision_log, save_decision_log
from llmforage.viz import animate as anim
from llmforage.viz.decisions import (
    DecisionLogMismatch,
    one_line,
    recorded_decisions,
    trial_decisions,
)
from llmforage.viz.html import content_policy, inert_json, viewer_data, write_viewer
from llmforage.viz.snapshots import NoTripError, snapshot_strip, trip_moments
from needs import need_program
from watch_data import HOSTILE, SEEDS, record_run

runner = CliRunner()


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return record_run(tmp_path_factory.mktemp("watch"))


@pytest.fixture(scope="module")
def traj(run):
    return run[0]


@pytest.fixture(scope="module")
def records(run):
    return run[1]


def invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


# --- decisions placed in the recording -------------------------------------------------------------


def test_every_record_meets_its_recorded_decision_point(traj, records):
    for trial, seed in enumerate(SEEDS):
        placed = trial_decisions(traj, trial, records)
        requests = traj.events_of(trial, "request")
        assert len(placed) == len(requests) > 0
        mine = [r for r in records if r.seed == seed]
        assert sorted((d.record.robot, d.record.decision_index) for d in placed) == sorted(
            (r.robot, r.decision_index) for r in mine
        )
        for d in placed:
            assert d.record.seed == seed and d.record.robot == d.robot
            assert d.record.sim_time == pytest.approx(d.time, abs=traj.dt / 2)
            assert d.acted == pytest.approx(d.time + d.record.wait_s, abs=traj.dt)
            if not d.record.infeasible:
                assert d.action == d.record.action
            row = requests[(requests[:, 1] == d.robot) & np.isclose(requests[:, 0], d.time)][0]
            assert (d.x, d.y) == (row[4], row[5])
    assert {d.fallback for d in trial_decisions(traj, 0, records)} >= {None, "not_allowed"}


def test_records_go_to_trials_by_seed_not_batch_position(tmp_path, records):
    swapped, _, _, _ = record_run(tmp_path, seeds=tuple(reversed(SEEDS)))
    for trial in range(2):
        placed = trial_decisions(swapped, trial, records)
        assert {d.record.seed for d in placed} == {int(swapped.seeds[trial])}
        assert all(d.record.trial != trial for d in placed)  # the log's batch index is the other one


def test_a_log_of_another_run_is_refused(traj, records):
    foreign = [dataclasses.replace(r, seed=r.seed + 100) for r in records]
    with pytest.raises(DecisionLogMismatch, match="seeds 121, 122"):
        trial_decisions(traj, 0, foreign)
    shifted = [dataclasses.replace(r, sim_time=r.sim_time + 3.0) for r in records]
    with pytest.raises(DecisionLogMismatch, match="no matching decision point"):
        trial_decisions(traj, 0, shifted)
    duplicated = [*records, records[0]]
    with pytest.raises(DecisionLogMismatch):
        trial_decisions(traj, int(SEEDS.index(records[0].seed)), duplicated)


def test_the_recording_alone_has_its_decision_points(traj):
    placed = recorded_decisions(traj, 0)
    actions = traj.events_of(0, "action")
    assert [d.record for d in placed] == [None] * len(placed)
    assert sorted(d.acted for d in placed if d.acted is not None) == sorted(actions[:, 0].tolist())
    assert all(d.time <= d.acted for d in placed if d.acted is not None)


def test_one_line_flattens_and_clips_model_text():
    assert one_line("a\n\tb\u2028c  d", 20) == "a b c d"
    clipped = one_line("x" * 50, 10)
    assert len(clipped) == 10 and clipped.endswith("…")
    assert one_line(None, 5) == ""


# --- animation ---------------------------------------------------------------------------------------


def _gif_frames(path) -> list[Image.Image]:
    with Image.open(path) as gif:
        frames = []
        for k in range(gif.n_frames):
            gif.seek(k)
            frames.append(gif.convert("RGB"))
        return frames


def test_gif_with_decisions_has_its_frames_size_and_moving_content(tmp_path, traj, records):
    placed = trial_decisions(traj, 0, records)
    seen = []
    path = anim.animate(
        traj, 0, tmp_path / "t.gif", fps=10, every=4, dpi=50, decisions=placed,
        progress=lambda done, total: seen.append((done, total)),
    )  # fmt: skip
    frames = _gif_frames(path)
    expected = len(anim.frame_indices(traj.poses.shape[0], 4))
    assert len(frames) == expected and seen[-1] == (expected, expected) and len(seen) == expected
    assert frames[0].size == (round(7.6 * 50), round(5.6 * 50))
    changed = [ImageChops.difference(a, b).getbbox() is not None for a, b in itertools.pairwise(frames)]
    assert sum(changed) >= 0.8 * len(changed)
    # A decision ring (amber, not the searching orange) is drawn in the arena on some frame, on none before
    # the first decision.
    amber = np.array([255, 179, 0])
    w, h = frames[0].size
    arena = (slice(int(0.09 * h), int(0.99 * h)), slice(int(0.01 * w), int(0.69 * w)))
    rings = [int((np.abs(np.asarray(f)[arena].astype(int) - amber).max(axis=2) < 12).sum()) for f in frames]
    first = int(np.searchsorted(traj.frame_times[anim.frame_indices(traj.poses.shape[0], 4)], placed[0].time))
    assert max(rings) > 20 and max(rings[:first] or [0]) < 5
    assert not list(tmp_path.glob(".*partial*"))


def test_blitted_frames_with_the_panel_equal_full_redraws(traj, records):
    placed = trial_decisions(traj, 0, records)
    # frames around decisions: the panel changes on some and stays on others
    frames = np.unique([anim.nearest_frame(traj, d.time + dt) for d in placed[:4] for dt in (0.0, 1.0, 2.0)])
    fig, scene = anim._scene_figure(traj, 0, 20.0, 50, placed)
    blitted = list(anim._render_frames(fig, scene, frames))
    for frame, picture in zip(frames, blitted, strict=True):
        fig2, scene2 = anim._scene_figure(traj, 0, 20.0, 50, placed)
        scene2.update(int(frame))
        fig2.canvas.draw()
        full = np.asarray(fig2.canvas.buffer_rgba())[..., :3]
        assert np.abs(full.astype(int) - picture.astype(int)).mean() < 0.5, frame


def test_speed_sets_the_stride(traj):
    frame_dt = traj.dt * traj.record_every
    frames = anim.animation_frames(traj, fps=10, speed=30.0)
    np.testing.assert_array_equal(frames, np.arange(0, traj.poses.shape[0], round(30 / (10 * frame_dt))))
    with pytest.raises(ValueError, match="slowest"):
        anim.animation_frames(traj, fps=10, speed=1.0)


def test_the_panel_lists_the_latest_decisions_with_fallback_and_rationale(traj, records):
    placed = trial_decisions(traj, 0, records)
    _fig, scene = anim._scene_figure(traj, 0, 20.0, 40, placed)
    fallback = next(d for d in placed if d.fallback)
    scene.update(anim.nearest_frame(traj, fallback.time + 0.5))
    text = scene.panel.get_text()
    assert f"robot {fallback.robot}" in text and "fallback: not_allowed" in text
    hostile = next(d for d in placed if d.robot == 0)
    scene.update(anim.nearest_frame(traj, hostile.time + 0.5))
    assert "</script><script>" in scene.panel.get_text()
    later = trial_decisions(traj, 1, records)  # trial 1 has robots following pheromones not yet laid
    infeasible = next(d for d in later if d.infeasible)
    _fig, other = anim._scene_figure(traj, 1, 20.0, 40, later)
    other.update(anim.nearest_frame(traj, infeasible.time + 0.5))
    assert "-> follow pheromone (infeasible)" in other.panel.get_text()
    scene.update(0)
    assert "none yet" in scene.panel.get_text()
    assert all(len(line) <= anim.DECISION_LINE + 2 for line in anim.decision_lines(hostile))


# --- snapshot strip ----------------------------------------------------------------------------------


def test_snapshot_strip_shows_one_robots_pickup_deposit_and_decision(tmp_path, traj, records):
    placed = trial_decisions(traj, 0, records)
    robot, moments = trip_moments(traj, 0, None, placed)
    assert [m.kind for m in moments] == ["pickup", "deposit", "decision"]
    pick, drop, decide = moments
    assert pick.time < drop.time <= decide.time
    picks = traj.events_of(0, "pickup")
    assert pick.time == picks[picks[:, 1] == robot][0, 0]
    drops = traj.events_of(0, "deposit")
    assert drop.time == drops[(drops[:, 1] == robot) & (drops[:, 0] >= pick.time)][0, 0]
    decision = next(d for d in placed if d.robot == robot and d.time >= drop.time)
    assert decide.decision == decision and decision.fallback is None  # an answered decision is preferred
    # robot 1's answers at the nest are not allowed (trial 1: in trial 0 it makes no whole trip in 150 s)
    fell_back = trip_moments(traj, 1, 1, trial_decisions(traj, 1, records))[1][-1]
    assert fell_back.decision.fallback == "not_allowed"
    assert "(fallback: not_allowed)" in fell_back.caption.replace("\n", " ")
    assert decide.shown_at >= decision.acted
    assert decision.record.rationale[:20] in decide.caption.replace("\n", " ")
    path = snapshot_strip(traj, 0, tmp_path / "strip.png", decisions=placed, dpi=60)
    with Image.open(path) as img:
        assert img.size == (12 * 60, round(5.2 * 60))
        rgb = np.asarray(img.convert("RGB")).astype(int)
    panels = np.array_split(rgb[int(0.25 * rgb.shape[0]) : int(0.85 * rgb.shape[0])], 3, axis=1)
    assert np.abs(panels[0][:, :230] - panels[1][:, :230]).mean() > 0.5  # the robot moved in between


def test_snapshot_strip_of_a_robot_without_a_whole_trip_is_refused(traj, records):
    placed = trial_decisions(traj, 1, records)
    lacking = [
        r for r in range(4) if r not in {d.robot for d in placed if d.event == "POST_DEPOSIT_DECISION"}
    ]
    if not lacking:
        pytest.skip("every robot completed a trip in this recording")
    with pytest.raises(NoTripError, match="robots that do"):
        trip_moments(traj, 1, lacking[0], placed)


# --- viewer data ---------------------------------------------------------------------------------------


def _inline_json(text: str) -> str:
    match = re.search(r'<script type="application/json" id="trajectory">(.*?)</script>', text, re.S)
    assert match
    return match.group(1)


def test_viewer_carries_every_decision_inert(tmp_path, traj, records):
    placed = trial_decisions(traj, 0, records)
    path = write_viewer(traj, 0, tmp_path / "v.html", decisions=placed)
    text = path.read_text(encoding="utf-8")
    payload = _inline_json(text)
    assert not re.search(r"[<>&\u2028\u2029]", payload)
    data = json.loads(payload)
    q = data["decisions"]
    assert len(q["t"]) == len(placed) and q["robot"] == [d.robot for d in placed]
    assert q["rationale"] == [d.rationale for d in placed] and HOSTILE in q["rationale"]
    assert q["fallback"] == [d.fallback or "" for d in placed]
    assert q["infeasible"] == [int(d.record.infeasible) for d in placed]
    later = viewer_data(traj, 1, decisions=trial_decisions(traj, 1, records))["decisions"]
    assert sum(later["infeasible"]) == sum(r.infeasible for r in records if r.seed == SEEDS[1]) > 0
    assert [q["action_names"][a] for a in q["action"]] == [d.action for d in placed]
    assert q["prompt"] == [d.record.prompt for d in placed]
    assert q["latency"] == pytest.approx([d.record.latency_s for d in placed], abs=1e-4)
    # The hostile text appears nowhere as markup, and its "__DATA__" was not substituted again.
    assert text.count("<script") == 2 and "<img" not in text
    assert text.count(payload) == 1
    script = text.split("<script>", 1)[1].split("</script>", 1)[0]
    assert content_policy(script) in text
    assert "innerHTML" not in script and "insertAdjacentHTML" not in script


def test_inert_json_is_the_same_value():
    value = {"s": "</script><!-- & \u2028 \u2029 >", "n": [1, 2.5]}
    assert json.loads(inert_json(value)) == value


def test_viewer_without_a_log_has_the_recorded_decision_points(traj):
    data = viewer_data(traj, 0)
    q = data["decisions"]
    assert len(q["t"]) == len(traj.events_of(0, "request")) and set(q["logged"]) == {0}
    assert data["trips"]["deposit_t"] == traj.events_of(0, "deposit")[:, 0].round(3).tolist()


_HARNESS = r"""
const fs = require("fs");
const page = fs.readFileSync(process.argv[2], "utf8");
const json = page.match(/<script type="application\/json" id="trajectory">([\s\S]*?)<\/script>/)[1];
const code = page.match(/<script>([\s\S]*?)<\/script>/)[1];
const ctx = new Proxy({}, {
  get: (t, n) => (n in t ? t[n] : () => {}), set: (t, n, v) => ((t[n] = v), true),
});
const made = [];
function element(id) {
  const el = { id, width: 640, height: 640, value: "30", checked: false, style: {}, children: [],
    textContent: id === "trajectory" ? json : "", getContext: () => ctx, addEventListener(type, fn) {
      this.listeners = this.listeners || {}; this.listeners[type] = fn; },
    appendChild(c) { this.children.push(c); }, replaceChildren() { this.children = []; } };
  made.push(el);
  return el;
}
const elements = {};
globalThis.document = {
  getElementById: (id) => (elements[id] = elements[id] || element(id)),
  createElement: (tag) => element(tag), createTextNode: (t) => ({ t }), addEventListener() {},
};
globalThis.requestAnimationFrame = () => 0;
eval(code);
const V = globalThis.llmforageViewer, rows = elements.decisions.children;
const out = { visible: [], deciding: [] };
for (let i = 0; i < V.data.frames; i++) {
  V.render(i);
  out.visible.push(rows.filter((r) => !r.hidden).length);
  out.deciding.push([...V.deciding(i)].sort());
}
const hostile = rows.findIndex((r) => r.children.some((c) => c.textContent.includes("</script>")));
rows[hostile].listeners.click();
out.jumped = V.state();
out.detail = elements.detail.children.map((c) => c.textContent);
V.follow(0);
out.follow = elements.follow.textContent;
console.log(JSON.stringify(out));
"""


def test_viewer_script_lists_decisions_up_to_the_time_and_jumps(tmp_path, traj, records):
    placed = trial_decisions(traj, 0, records)
    path = write_viewer(traj, 0, tmp_path / "v.html", decisions=placed)
    harness = tmp_path / "harness.js"
    harness.write_text(_HARNESS)
    node = need_program("node", "the viewer's JavaScript runs in it (make test installs Debian's nodejs)")
    done = subprocess.run([node, str(harness), str(path)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    times = traj.frame_times
    asked = np.array([d.time for d in placed])
    assert out["visible"] == [int((asked <= t + 1e-9).sum()) for t in times]
    for t, robots in zip(times, out["deciding"], strict=True):
        live = {d.robot for d in placed if d.time <= t + 1e-9 and d.shown_until + anim.DECISION_LINGER_S >= t}
        assert robots == sorted(live)
    # The rows are newest first: the hostile row is the newest of robot 0's decisions.
    k = max(i for i, d in enumerate(placed) if d.robot == 0)
    assert out["jumped"]["selected"] == k and out["jumped"]["followed"] == 0
    assert times[out["jumped"]["frame"]] >= placed[k].time > times[out["jumped"]["frame"] - 1]
    assert HOSTILE in out["detail"] and placed[k].record.prompt.split(",")[0][2:10] in "\n".join(
        out["detail"]
    )
    assert out["follow"].startswith("robot 0") and "trip" in out["follow"]


# --- the commands ------------------------------------------------------------------------------------


def test_animate_view_and_snapshots_commands(tmp_path, run):
    traj, _, recording, log = run
    gif = tmp_path / "a" / "trial.gif"
    res = invoke("animate", recording, "--decisions", log, "--out", gif, "--trial", 1, "--speed", 20)
    assert res.exit_code == 0, res.output
    with Image.open(gif) as img:
        assert img.n_frames == len(anim.animation_frames(traj, 10.0, speed=20.0))
    assert "animation:" in res.stdout and "20x" in res.stdout
    html = tmp_path / "v.html"
    res = invoke("view", recording, "--decisions", log, "--out", html)
    assert res.exit_code == 0, res.output
    data = json.loads(_inline_json(html.read_text(encoding="utf-8")))
    assert data["seed"] == SEEDS[0] and set(data["decisions"]["logged"]) == {1}
    res = invoke("snapshots", recording, "--decisions", log)
    assert res.exit_code == 0, res.output
    strips = list(recording.parent.glob("run_trial0_robot*_snapshots.png"))
    assert len(strips) == 1 and strips[0].name in res.stdout.replace("\n", "")


@pytest.fixture
def broken_inputs(tmp_path, run):
    _, _, recording, log = run
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(recording.read_bytes()[:200])
    not_json = tmp_path / "bad.jsonl"
    not_json.write_text('{"trial": 0\n')
    other_run = tmp_path / "other.jsonl"
    save_decision_log([dataclasses.replace(r, seed=r.seed + 7) for r in load_decision_log(log)], other_run)
    return {
        "recording": recording,
        "log": log,
        "corrupt": corrupt,
        "not_json": not_json,
        "other_run": other_run,
        "missing": tmp_path / "missing.npz",
    }


BAD = [
    ("animate", ["{missing}", "--out", "{out}.gif"], "no such recording"),
    ("animate", ["{corrupt}", "--out", "{out}.gif"], "not a readable llmforage recording"),
    ("view", ["{recording}", "--out", "{out}.html", "--trial", "2"], "--trial = 2"),
    ("view", ["{recording}", "--out", "{out}.html", "--decisions", "{not_json}"], "not a decision record"),
    ("view", ["{recording}", "--out", "{out}.html", "--decisions", "{other_run}"], "same run"),
    ("snapshots", ["{recording}", "--out", "{out}.png", "--decisions", "{missing}"], "no such file"),
    ("animate", ["{recording}", "--out", "{out}.avi"], ".gif or .mp4"),
    ("view", ["{recording}", "--out", "{out}.txt"], ".html"),
    ("snapshots", ["{recording}", "--out", "{out}.jpg"], ".png"),
    ("animate", ["{recording}", "--out", "{out}.gif", "--fps", "0"], "--fps = 0"),
    ("animate", ["{recording}", "--out", "{out}.gif", "--speed", "-3"], "--speed = -3"),
    ("animate", ["{recording}", "--out", "{out}.gif", "--speed", "2"], "slowest"),
    ("snapshots", ["{recording}", "--out", "{out}.png", "--robot", "9"], "robot = 9"),
]


@pytest.mark.parametrize(("command", "args", "message"), BAD, ids=[f"{c}-{m}" for c, _, m in BAD])
def test_bad_input_exits_2_with_one_message_and_writes_nothing(
    tmp_path, broken_inputs, command, args, message
):
    out_dir = tmp_path / "written"
    names = {**broken_inputs, "out": out_dir / "x"}
    before = sorted(p.name for p in broken_inputs["recording"].parent.iterdir())
    res = invoke(command, *[a.format(**names) for a in args])
    assert res.exit_code == 2, res.output
    assert message in res.output
    assert res.output.count("error:") == 1 and "Traceback" not in res.output
    assert not out_dir.exists()
    assert sorted(p.name for p in broken_inputs["recording"].parent.iterdir()) == before


def test_rich_markup_in_a_path_is_printed_as_text(tmp_path):
    res = invoke("view", tmp_path / "[bold]nope[/bold].npz", "--out", tmp_path / "v.html")
    assert res.exit_code == 2
    assert "[bold]nope[/bold].npz" in res.output


def test_mp4_without_any_ffmpeg_exits_2_and_writes_nothing(tmp_path, run, monkeypatch):
    monkeypatch.setattr(anim.shutil, "which", lambda name: None)
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)
    res = invoke("animate", run[2], "--out", tmp_path / "out" / "t.mp4")
    assert res.exit_code == 2 and "needs ffmpeg" in res.output
    assert not (tmp_path / "out").exists()
