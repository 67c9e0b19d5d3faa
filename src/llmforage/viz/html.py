"""A self-contained HTML replay viewer for one recorded trial, after brax's ``io/html.py``: the trajectory
goes into the page as inline JSON and a small inline script draws it on a canvas, with play/pause, a time
slider and a speed choice.  No external URL is referenced, so the file opens offline and can be mailed.

The picture is the animation's (``viz.animate``), i.e. the paper's arena figure in motion: walls, the red
nest, remaining resources, pheromone waypoints whose opacity is their weight, robots coloured by CPFA state
with a black dot when carrying, and a short trail.  To stay small, positions are stored in millimetres and
headings in milliradians as integers, resources once with their pickup time, and pheromones as their laying
events, from which the page recomputes each weight exactly as ``Trajectory.pheromones_at`` does.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

from llmforage.engine.codes import RobotState
from llmforage.engine.trajectory import Trajectory
from llmforage.viz.animate import frame_indices
from llmforage.viz.scene import (
    FLOOR_COLOUR,
    NEST_COLOUR,
    PHEROMONE_COLOUR,
    RESOURCE_COLOUR,
    RESOURCE_RADIUS,
    STATE_COLOURS,
    TRAIL_COLOUR,
    WALL_COLOUR,
    as_trajectory,
    check_trial,
    has_walls,
)

VIEWER_VERSION = 1


def _mm(values: np.ndarray) -> list[int]:
    return np.round(np.asarray(values, dtype=float) * 1000.0).astype(np.int64).ravel().tolist()


def viewer_data(
    traj: Trajectory, trial: int, every: int = 1, max_frames: int | None = 3000, trail: float = 20.0
) -> dict:
    """The JSON the page replays (also what tests compare with the trajectory)."""
    b = check_trial(traj, trial)
    r = int(traj.robots[b])
    frames = frame_indices(traj.poses.shape[0], every, max_frames)
    times = traj.frame_times[frames]
    poses = traj.poses[frames, b, :r].astype(float)
    items = np.asarray(traj.items[b], dtype=float).reshape(-1, 2)
    picks = traj.events_of(b, "pickup")
    # -1 = never picked up; an item is drawn while its pickup time is later than the frame's time.
    picked = np.full(len(items), -1.0)
    for t, idx in zip(picks[:, 0], picks[:, 3].astype(np.int64), strict=True):
        if picked[idx] < 0 or t < picked[idx]:
            picked[idx] = t
    laid = traj.events_of(b, "pheromone")
    frame_dt = float(times[1] - times[0]) if len(times) > 1 else traj.dt * traj.record_every
    return {
        "version": VIEWER_VERSION,
        "trial": b,
        "seed": int(traj.seeds[b]),
        "arena": float(traj.arena_size[b]),
        "walls": bool(has_walls(traj, b)),
        "nest_radius": float(traj.nest_radius),
        "robot_radius": float(traj.robot_radius),
        "resource_radius": RESOURCE_RADIUS,
        "robots": r,
        "frames": len(frames),
        "frame_dt": frame_dt,
        "trail_frames": max(0, int(round(trail / frame_dt))),
        "times": np.round(times, 3).tolist(),
        "x": _mm(poses[:, :, 0]),
        "y": _mm(poses[:, :, 1]),
        "heading": _mm(poses[:, :, 2]),
        "state": traj.robot_state[frames, b, :r].astype(int).ravel().tolist(),
        "carrying": traj.carrying[frames, b, :r].astype(int).ravel().tolist(),
        "deposited": traj.deposited[frames, b].astype(int).tolist(),
        "remaining": traj.remaining[frames, b].astype(int).tolist(),
        "items": _mm(items),
        "picked": np.round(picked, 3).tolist(),
        "pheromones": {
            "t": np.round(laid[:, 0], 3).tolist(),
            "x": _mm(laid[:, 3]),
            "y": _mm(laid[:, 4]),
            "lambda_d": float(traj.lambda_d[b]),
            "threshold": float(traj.pheromone_threshold),
        },
        "colours": {
            "states": [STATE_COLOURS[s] for s in RobotState],
            "state_names": [s.name.lower() for s in RobotState],
            "floor": FLOOR_COLOUR,
            "wall": WALL_COLOUR,
            "nest": NEST_COLOUR,
            "resource": RESOURCE_COLOUR,
            "pheromone": PHEROMONE_COLOUR,
            "trail": TRAIL_COLOUR,
        },
    }


_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>__TITLE__</title>
<style>
body { font: 14px sans-serif; margin: 12px; color: #222; }
#wrap { display: flex; gap: 16px; align-items: flex-start; }
canvas { border: 1px solid #ccc; }
#controls { margin-top: 8px; display: flex; gap: 8px; align-items: center; }
#slider { width: 420px; }
#info { font-family: monospace; white-space: pre; }
.key { display: inline-block; width: 12px; height: 12px; border-radius: 6px; margin-right: 6px; }
</style>
</head>
<body>
<h3>__TITLE__</h3>
<div id="wrap">
<div>
<canvas id="arena" width="640" height="640"></canvas>
<div id="controls">
<button id="play">play</button>
<input id="slider" type="range" min="0" max="0" value="0">
<select id="speed">
<option value="5">5x</option><option value="10">10x</option><option value="30" selected>30x</option>
<option value="60">60x</option><option value="120">120x</option>
</select>
</div>
</div>
<div><div id="info"></div><div id="legend"></div></div>
</div>
<script type="application/json" id="trajectory">__DATA__</script>
<script>
"use strict";
(function () {
  const D = JSON.parse(document.getElementById("trajectory").textContent);
  const R = D.robots, F = D.frames, C = D.colours, P = D.pheromones;
  const canvas = document.getElementById("arena");
  const ctx = canvas.getContext("2d");
  const slider = document.getElementById("slider");
  const button = document.getElementById("play");
  const speed = document.getElementById("speed");
  const info = document.getElementById("info");
  const half = D.arena / 2, margin = 0.03 * D.arena;
  const scale = canvas.width / (D.arena + 2 * margin);
  const px = (x) => (x / 1000 + half + margin) * scale;
  const py = (y) => (half + margin - y / 1000) * scale;

  function aliveItems(i) {
    const t = D.times[i], out = [];
    for (let k = 0; k < D.picked.length; k++) {
      if (D.picked[k] < 0 || D.picked[k] > t + 1e-9) out.push(k);
    }
    return out;
  }
  function activePheromones(i) {
    const t = D.times[i], out = [];
    for (let k = 0; k < P.t.length; k++) {
      if (P.t[k] > t + 1e-9) continue;
      const w = Math.exp(-P.lambda_d * (t - P.t[k]));
      if (w > P.threshold) out.push([P.x[k], P.y[k], w]);
    }
    return out;
  }
  function disk(x, y, r, colour) {
    ctx.beginPath();
    ctx.arc(px(x), py(y), r * scale, 0, 2 * Math.PI);
    ctx.fillStyle = colour;
    ctx.fill();
  }
  function render(i) {
    ctx.globalAlpha = 1;
    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    const s = D.arena * scale, o = margin * scale;
    ctx.fillStyle = C.floor;
    ctx.fillRect(o, o, s, s);
    ctx.strokeStyle = D.walls ? C.wall : "#9e9e9e";
    ctx.lineWidth = D.walls ? 3 : 1;
    ctx.strokeRect(o, o, s, s);
    disk(0, 0, D.nest_radius, C.nest);
    for (const k of aliveItems(i)) disk(D.items[2 * k], D.items[2 * k + 1], D.resource_radius, C.resource);
    for (const [x, y, w] of activePheromones(i)) {
      ctx.globalAlpha = Math.min(1, w);
      ctx.fillStyle = C.pheromone;
      const h = 0.06 * scale;
      ctx.beginPath();
      ctx.moveTo(px(x), py(y) - h); ctx.lineTo(px(x) + h, py(y));
      ctx.lineTo(px(x), py(y) + h); ctx.lineTo(px(x) - h, py(y));
      ctx.fill();
    }
    ctx.globalAlpha = 0.6;
    ctx.strokeStyle = C.trail;
    ctx.lineWidth = 1;
    const lo = Math.max(0, i - D.trail_frames);
    for (let r = 0; r < R && i > lo; r++) {
      ctx.beginPath();
      ctx.moveTo(px(D.x[lo * R + r]), py(D.y[lo * R + r]));
      for (let f = lo + 1; f <= i; f++) ctx.lineTo(px(D.x[f * R + r]), py(D.y[f * R + r]));
      ctx.stroke();
    }
    ctx.globalAlpha = 1;
    for (let r = 0; r < R; r++) {
      const j = i * R + r, x = D.x[j], y = D.y[j], th = D.heading[j] / 1000;
      disk(x, y, D.robot_radius, C.states[D.state[j]] || "#000000");
      ctx.strokeStyle = "#1a1a1a";
      ctx.lineWidth = 1;
      ctx.stroke();
      ctx.beginPath();
      ctx.moveTo(px(x), py(y));
      const reach = 1.6 * D.robot_radius * 1000;
      ctx.lineTo(px(x + reach * Math.cos(th)), py(y + reach * Math.sin(th)));
      ctx.stroke();
      if (D.carrying[j]) disk(x, y, 0.45 * D.robot_radius, C.resource);
    }
    info.textContent = "t = " + D.times[i].toFixed(1) + " s\\n" +
      "deposited " + D.deposited[i] + "\\n" +
      "in arena  " + D.remaining[i] + " / " + D.picked.length + "\\n" +
      "frame " + (i + 1) + " / " + F;
    slider.value = String(i);
  }

  let frame = 0, playing = false, simTime = 0, last = null;
  function tick(now) {
    if (!playing) return;
    if (last !== null) simTime += (now - last) / 1000 * Number(speed.value);
    last = now;
    const next = Math.min(F - 1, Math.floor(simTime / D.frame_dt));
    if (next !== frame) { frame = next; render(frame); }
    if (frame >= F - 1) { setPlaying(false); return; }
    requestAnimationFrame(tick);
  }
  function setPlaying(on) {
    playing = on;
    button.textContent = on ? "pause" : "play";
    if (on) {
      if (frame >= F - 1) frame = 0;
      simTime = frame * D.frame_dt;
      last = null;
      requestAnimationFrame(tick);
    }
  }
  button.addEventListener("click", () => setPlaying(!playing));
  slider.addEventListener("input", () => {
    frame = Number(slider.value);
    simTime = frame * D.frame_dt;
    render(frame);
  });
  document.addEventListener("keydown", (e) => {
    if (e.key === " ") { e.preventDefault(); setPlaying(!playing); }
    if (e.key === "ArrowRight") { frame = Math.min(F - 1, frame + 1); render(frame); }
    if (e.key === "ArrowLeft") { frame = Math.max(0, frame - 1); render(frame); }
  });
  const legend = document.getElementById("legend");
  C.state_names.forEach((name, k) => {
    const row = document.createElement("div");
    const key = document.createElement("span");
    key.className = "key";
    key.style.background = C.states[k];
    row.appendChild(key);
    row.appendChild(document.createTextNode(name));
    legend.appendChild(row);
  });
  slider.max = String(F - 1);
  render(0);
  globalThis.llmforageViewer = { data: D, render, aliveItems, activePheromones };
})();
</script>
</body>
</html>
"""


def write_viewer(
    traj: Trajectory | str | Path,
    trial: int,
    path: str | Path,
    every: int = 1,
    max_frames: int | None = 3000,
    trail: float = 20.0,
    title: str | None = None,
) -> Path:
    """Write one self-contained HTML file replaying ``trial`` of ``traj``."""
    traj = as_trajectory(traj)
    data = viewer_data(traj, trial, every=every, max_frames=max_frames, trail=trail)
    title = title or (
        f"llmforage replay · trial {data['trial']} · seed {data['seed']} · {data['robots']} robots · "
        f"{len(data['picked'])} resources · {data['arena']:g}×{data['arena']:g} m"
    )
    # "</" inside the JSON would close the <script> element early; "<\\/" is the same JSON string.
    payload = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    page = _PAGE.replace("__TITLE__", html.escape(title)).replace("__DATA__", payload)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(page, encoding="utf-8")
    return path
