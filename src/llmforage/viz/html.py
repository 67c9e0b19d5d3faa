"""A self-contained HTML replay viewer for one recorded trial, after brax's ``io/html.py``: the trajectory
and its decisions go into the page as inline JSON and a small inline script draws them on a canvas, with
play/pause, a speed choice and a scrub bar.  No external URL is referenced, so the file opens offline and
can be mailed.

The picture is the animation's (``viz.animate``), i.e. the paper's arena figure in motion: walls, every red
nest where it is in the frame (numbered when several, with its arrival ring: docs/mpfa.md, "Nests") and
each dynamic depot's track so far (docs/mpfa.md, "Dynamic depots"), remaining resources, pheromone
waypoints whose opacity is their weight, robots coloured by CPFA state with a black dot when carrying, a
short trail, and a ring on every robot waiting for a decision.  A click on
a robot follows it (its state, the resource it carries, its trip); the decision panel lists the decisions up
to the current time (docs/llm-foraging.md, "Prompt": robot, event, prompt fields, answer, action, fallback
reason, latency), and a click on one jumps there.

Model text is untrusted input to this page: the JSON is inert (``<script type="application/json">`` with
``<``, ``>``, ``&`` and U+2028/9 written as ``\\uXXXX``), the script writes every datum with ``textContent``
(never ``innerHTML``), and a Content-Security-Policy lets only the viewer's own script run (by its hash) and
no request leave the page.

To stay small, positions are stored in millimetres and headings in milliradians as integers (the nests' per
frame too: a recording from before several nests is one nest at the origin), resources once with their
pickup time, pheromones as their laying events (the page recomputes each weight exactly as
``Trajectory.pheromones_at`` does), and decisions as columns.
"""

from __future__ import annotations

import base64
import hashlib
import html
import json
import re
from pathlib import Path

import numpy as np

from llmforage.engine.codes import Action, Event, LogColumn, RobotState
from llmforage.engine.trajectory import Trajectory
from llmforage.viz.animate import DECISION_COLOUR, DECISION_LINGER_S, FOCUS_COLOUR, frame_indices
from llmforage.viz.decisions import EVENT_LABELS, PlacedDecision, recorded_decisions
from llmforage.viz.scene import (
    ARRIVAL_ALPHA,
    DEPOT_TRACK_COLOUR,
    FLOOR_COLOUR,
    NEST_COLOUR,
    PHEROMONE_COLOUR,
    RESOURCE_COLOUR,
    RESOURCE_RADIUS,
    STATE_COLOURS,
    TRAIL_COLOUR,
    WALL_COLOUR,
    RecordedNests,
    as_trajectory,
    check_trial,
    has_walls,
)

VIEWER_VERSION = 3


def _mm(values: np.ndarray) -> list[int]:
    return np.round(np.asarray(values, dtype=float) * 1000.0).astype(np.int64).ravel().tolist()


def _seconds(values) -> list[float]:
    return np.round(np.asarray(values, dtype=float), 3).tolist()


def decision_columns(decisions: list[PlacedDecision]) -> dict:
    """The decisions as columns (names once, codes per decision); text fields are "" without a record."""
    events = [e.name for e in Event]
    actions = [a.name for a in Action]
    records = [d.record for d in decisions]

    def field(name: str, empty=""):
        return [empty if r is None or getattr(r, name) is None else getattr(r, name) for r in records]

    return {
        "event_names": events,
        "event_labels": [EVENT_LABELS.get(e, e) for e in events],
        "action_names": actions,
        "t": _seconds([d.time for d in decisions]),
        "acted": _seconds([-1.0 if d.acted is None else d.acted for d in decisions]),
        "robot": [d.robot for d in decisions],
        "event": [events.index(d.event) for d in decisions],
        "action": [-1 if d.action is None else actions.index(d.action) for d in decisions],
        "x": _mm([d.x for d in decisions]),
        "y": _mm([d.y for d in decisions]),
        "logged": [int(r is not None) for r in records],
        "prompt": field("prompt"),
        "answer": field("raw_answer"),
        "rationale": field("rationale"),
        "fallback": field("fallback"),
        "error": field("error"),
        "infeasible": [int(bool(r is not None and r.infeasible)) for r in records],
        "latency": np.round(field("latency_s", 0.0), 4).tolist(),
        "wait": np.round(field("wait_s", 0.0), 4).tolist(),
        "tokens_in": field("tokens_in", 0),
        "tokens_out": field("tokens_out", 0),
        "model": sorted({f"{r.backend} {r.model}".strip() for r in records if r is not None}),
    }


def viewer_data(
    traj: Trajectory,
    trial: int,
    every: int = 1,
    max_frames: int | None = 3000,
    trail: float = 20.0,
    decisions: list[PlacedDecision] | None = None,
) -> dict:
    """The JSON the page replays (also what tests compare with the trajectory).  ``decisions`` default to
    the recording's own decision points, without the model's text."""
    b = check_trial(traj, trial)
    r = int(traj.robots[b])
    frames = frame_indices(traj.poses.shape[0], every, max_frames)
    times = traj.frame_times[frames]
    poses = traj.poses[frames, b, :r].astype(float)
    items = np.asarray(traj.items[b], dtype=float).reshape(-1, 2)
    picks = traj.events_of(b, "pickup")
    # -1 = never picked up; an item is drawn while its pickup time is later than the frame's time.
    picked = np.full(len(items), -1.0)
    picked_items = picks[:, LogColumn.PICKUP_ITEM].astype(np.int64)
    for t, idx in zip(picks[:, LogColumn.TIME], picked_items, strict=True):
        if picked[idx] < 0 or t < picked[idx]:
            picked[idx] = t
    drops = traj.events_of(b, "deposit")
    laid = traj.events_of(b, "pheromone")
    frame_dt = float(times[1] - times[0]) if len(times) > 1 else traj.dt * traj.record_every
    nests = RecordedNests.of(traj, b)
    return {
        "version": VIEWER_VERSION,
        "trial": b,
        "seed": int(traj.seeds[b]),
        "arena": float(traj.arena_size[b]),
        "walls": bool(has_walls(traj, b)),
        "nest_radius": float(traj.nest_radius),
        "robot_radius": float(traj.robot_radius),
        "resource_radius": RESOURCE_RADIUS,
        "nests": {
            "count": int(nests.track.shape[1]),
            "x": _mm(nests.track[frames, :, 0]),
            "y": _mm(nests.track[frames, :, 1]),
            "arrival_radius": nests.arrival,
            "dynamic": nests.dynamic,
        },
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
        "trips": {
            "pickup_t": _seconds(picks[:, LogColumn.TIME]),
            "pickup_robot": picks[:, LogColumn.ROBOT].astype(int).tolist(),
            "pickup_item": picks[:, LogColumn.PICKUP_ITEM].astype(int).tolist(),
            "deposit_t": _seconds(drops[:, LogColumn.TIME]),
            "deposit_robot": drops[:, LogColumn.ROBOT].astype(int).tolist(),
        },
        "pheromones": {
            "t": np.round(laid[:, LogColumn.TIME], 3).tolist(),
            "x": _mm(laid[:, LogColumn.PHEROMONE_X]),
            "y": _mm(laid[:, LogColumn.PHEROMONE_Y]),
            "lambda_d": float(traj.lambda_d[b]),
            "threshold": float(traj.pheromone_threshold),
        },
        "decisions": decision_columns(recorded_decisions(traj, b) if decisions is None else decisions),
        "decision_linger": DECISION_LINGER_S,
        "colours": {
            "states": [STATE_COLOURS[s] for s in RobotState],
            "state_names": [s.name.lower() for s in RobotState],
            "floor": FLOOR_COLOUR,
            "wall": WALL_COLOUR,
            "nest": NEST_COLOUR,
            "arrival_alpha": ARRIVAL_ALPHA,
            "depot_track": DEPOT_TRACK_COLOUR,
            "resource": RESOURCE_COLOUR,
            "pheromone": PHEROMONE_COLOUR,
            "trail": TRAIL_COLOUR,
            "decision": DECISION_COLOUR,
            "focus": FOCUS_COLOUR,
        },
    }


def inert_json(data: dict) -> str:
    """JSON that cannot end its ``<script>`` element or start markup, whatever strings it holds: ``<``,
    ``>`` and ``&`` are written as ``\\u003c`` etc. (the same JSON value), and so are U+2028/9, which old
    JavaScript parsers took for line ends."""
    text = json.dumps(data, separators=(",", ":"), ensure_ascii=False, allow_nan=False)
    for char in "<>&\u2028\u2029":
        text = text.replace(char, f"\\u{ord(char):04x}")
    return text


# The script element's whole text (the CSP hash covers it byte for byte); it begins with a newline.
_SCRIPT = r"""
"use strict";
(function () {
  const $ = (id) => document.getElementById(id);
  const D = JSON.parse($("trajectory").textContent);
  const R = D.robots, F = D.frames, C = D.colours, P = D.pheromones, Q = D.decisions, T = D.trips;
  const NS = D.nests, NN = NS.count;
  const N = Q.t.length;
  const canvas = $("arena"), ctx = canvas.getContext("2d");
  const slider = $("slider"), button = $("play"), speed = $("speed"), info = $("info");
  const followBox = $("follow"), list = $("decisions"), detail = $("detail"), heading = $("decisions-title");
  const onlyFollowed = $("only-followed");
  const half = D.arena / 2, margin = 0.03 * D.arena;
  const scale = canvas.width / (D.arena + 2 * margin);
  const px = (x) => (x / 1000 + half + margin) * scale;
  const py = (y) => (half + margin - y / 1000) * scale;
  const fmt = (t) => Number(t).toFixed(1);
  const label = (name) => String(name).toLowerCase().split("_").join(" ");
  let frame = 0, playing = false, simTime = 0, last = null, followed = -1, selected = -1, listKey = "";

  // Number of entries of the sorted array a that are <= t.
  function countUpTo(a, t) {
    let lo = 0, hi = a.length;
    while (lo < hi) { const mid = (lo + hi) >> 1; if (a[mid] <= t + 1e-9) lo = mid + 1; else hi = mid; }
    return lo;
  }
  // The first frame at or after time t.
  function frameAt(t) {
    let lo = 0, hi = F - 1;
    while (lo < hi) { const mid = (lo + hi) >> 1; if (D.times[mid] + 1e-9 < t) lo = mid + 1; else hi = mid; }
    return lo;
  }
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
  // Robots asking, or just having carried out, a decision at frame i.
  function deciding(i) {
    const t = D.times[i], out = new Set();
    for (let k = countUpTo(Q.t, t) - 1; k >= 0 && Q.t[k] > t - 600; k--) {
      const until = (Q.acted[k] >= 0 ? Q.acted[k] : Q.t[k]) + D.decision_linger;
      if (until >= t) out.add(Q.robot[k]);
    }
    return out;
  }
  function disk(x, y, r, colour) {
    ctx.beginPath();
    ctx.arc(px(x), py(y), r * scale, 0, 2 * Math.PI);
    ctx.fillStyle = colour;
    ctx.fill();
  }
  function ring(x, y, r, colour, width) {
    ctx.beginPath();
    ctx.arc(px(x), py(y), r * scale, 0, 2 * Math.PI);
    ctx.strokeStyle = colour;
    ctx.lineWidth = width;
    ctx.stroke();
  }
  // Nest k's position at frame i, in mm.
  function nestsAt(i) {
    const out = [];
    for (let k = 0; k < NN; k++) out.push([NS.x[i * NN + k], NS.y[i * NN + k]]);
    return out;
  }
  function drawNests(i) {
    if (NS.dynamic && i > 0) {
      ctx.globalAlpha = 0.8;
      ctx.strokeStyle = C.depot_track;
      ctx.lineWidth = 1.5;
      for (let k = 0; k < NN; k++) {
        ctx.beginPath();
        ctx.moveTo(px(NS.x[k]), py(NS.y[k]));
        for (let f = 1; f <= i; f++) ctx.lineTo(px(NS.x[f * NN + k]), py(NS.y[f * NN + k]));
        ctx.stroke();
      }
    }
    const reach = 1000 * (0.72 * Math.max(D.nest_radius, NS.arrival_radius) + 0.03);
    for (const [k, [x, y]] of nestsAt(i).entries()) {
      if (NS.arrival_radius > 0) {
        ctx.globalAlpha = C.arrival_alpha;
        ring(x, y, NS.arrival_radius, C.nest, 1.2);
      }
      ctx.globalAlpha = 1;
      disk(x, y, D.nest_radius, C.nest);
      if (NN > 1) {
        ctx.fillStyle = C.depot_track;
        ctx.font = "bold 11px sans-serif";
        ctx.textAlign = "left";
        ctx.textBaseline = "bottom";
        ctx.fillText(String(k), px(x + reach), py(y + reach));
      }
    }
    ctx.globalAlpha = 1;
  }
  function trail(r, lo, i) {
    ctx.beginPath();
    ctx.moveTo(px(D.x[lo * R + r]), py(D.y[lo * R + r]));
    for (let f = lo + 1; f <= i; f++) ctx.lineTo(px(D.x[f * R + r]), py(D.y[f * R + r]));
    ctx.stroke();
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
    drawNests(i);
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
    for (let r = 0; r < R && i > lo; r++) trail(r, lo, i);
    if (followed >= 0 && i > 0) {
      ctx.globalAlpha = 0.9;
      ctx.strokeStyle = C.focus;
      ctx.lineWidth = 2;
      trail(followed, Math.max(0, i - 3 * D.trail_frames), i);
    }
    ctx.globalAlpha = 1;
    const asking = deciding(i);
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
      if (asking.has(r)) ring(x, y, 1.9 * D.robot_radius, C.decision, 2);
      if (r === followed) ring(x, y, 2.8 * D.robot_radius, C.focus, 2);
    }
    if (selected >= 0) {
      const x = px(Q.x[selected]), y = py(Q.y[selected]), h = 5;
      ctx.strokeStyle = C.decision;
      ctx.lineWidth = 2;
      ctx.beginPath();
      ctx.moveTo(x - h, y - h); ctx.lineTo(x + h, y + h); ctx.moveTo(x - h, y + h); ctx.lineTo(x + h, y - h);
      ctx.stroke();
    }
    info.textContent = "t = " + fmt(D.times[i]) + " s\n" +
      "deposited " + D.deposited[i] + "\n" +
      "in arena  " + D.remaining[i] + " / " + D.picked.length + "\n" +
      "frame " + (i + 1) + " / " + F;
    slider.value = String(i);
    showFollowed(i);
    showList(i);
  }

  function showFollowed(i) {
    if (followed < 0) { followBox.textContent = "click a robot in the arena to follow it"; return; }
    const t = D.times[i], j = i * R + followed;
    let delivered = 0, carried = -1, pickedAt = 0, asked = 0, lastAsked = -1;
    for (let k = 0; k < T.deposit_t.length; k++) {
      if (T.deposit_robot[k] === followed && T.deposit_t[k] <= t + 1e-9) delivered++;
    }
    for (let k = 0; k < T.pickup_t.length; k++) {
      if (T.pickup_robot[k] !== followed || T.pickup_t[k] > t + 1e-9) continue;
      carried = T.pickup_item[k];
      pickedAt = T.pickup_t[k];
    }
    for (let k = 0; k < countUpTo(Q.t, t); k++) if (Q.robot[k] === followed) { asked++; lastAsked = k; }
    const lines = [
      "robot " + followed + " (click elsewhere in the arena to stop following)",
      "state     " + (C.state_names[D.state[j]] || "?"),
      "carrying  " + (D.carrying[j] && carried >= 0
        ? "resource " + carried + " (picked up at " + fmt(pickedAt) + " s)" : "nothing"),
      "trip      " + (delivered + 1) + " (" + delivered + " delivered so far)",
      "position  (" + (D.x[j] / 1000).toFixed(2) + ", " + (D.y[j] / 1000).toFixed(2) + ") m",
      "decisions " + asked + " so far" + (lastAsked >= 0 ? ", last: " + Q.event_labels[Q.event[lastAsked]] +
        " -> " + (Q.action[lastAsked] >= 0 ? label(Q.action_names[Q.action[lastAsked]]) : "(pending)") +
        " at " + fmt(Q.t[lastAsked]) + " s" : ""),
    ];
    followBox.textContent = lines.join("\n");
  }

  const rows = [];
  function decisionHead(k) {
    const action = Q.action[k] >= 0 ? label(Q.action_names[Q.action[k]]) : "(pending)";
    let text = fmt(Q.t[k]) + " s · robot " + Q.robot[k] + " · " + Q.event_labels[Q.event[k]];
    text += " -> " + action + (Q.infeasible[k] ? " (infeasible)" : "");
    if (Q.logged[k]) {
      text += " · " + (Q.fallback[k] ? "fallback: " + Q.fallback[k] : "model's answer");
      text += " · " + Number(Q.latency[k]).toFixed(2) + " s";
    }
    return text;
  }
  for (let k = N - 1; k >= 0; k--) {
    const row = document.createElement("li");
    row.className = "decision";
    const head = document.createElement("div");
    head.className = "head";
    head.textContent = decisionHead(k);
    row.appendChild(head);
    if (Q.rationale[k]) {
      const why = document.createElement("div");
      why.className = "why";
      why.textContent = Q.rationale[k];
      row.appendChild(why);
    }
    row.hidden = true;
    row.addEventListener("click", () => jumpTo(k));
    list.appendChild(row);
    rows[k] = row;
  }
  function showList(i) {
    const shown = countUpTo(Q.t, D.times[i]), only = onlyFollowed.checked && followed >= 0;
    const key = shown + "/" + (only ? followed : -1) + "/" + selected;
    if (key === listKey) return;
    listKey = key;
    let visible = 0;
    for (let k = 0; k < N; k++) {
      const on = k < shown && (!only || Q.robot[k] === followed);
      rows[k].hidden = !on;
      rows[k].className = k === selected ? "decision selected" : "decision";
      if (on) visible++;
    }
    heading.textContent = "decisions: " + shown + " of " + N + " so far" +
      (only ? " (" + visible + " of robot " + followed + ")" : "");
  }
  function entry(name, value) {
    const dt = document.createElement("dt");
    dt.textContent = name;
    const dd = document.createElement("dd");
    dd.textContent = value;
    detail.appendChild(dt);
    detail.appendChild(dd);
  }
  function promptFields(text) {
    let fields;
    try { fields = JSON.parse(text); } catch (e) { return text; }
    if (fields === null || typeof fields !== "object") return text;
    const lines = [];
    (function walk(value, prefix) {
      if (value !== null && typeof value === "object" && !Array.isArray(value)) {
        for (const key of Object.keys(value)) walk(value[key], prefix ? prefix + "." + key : key);
      } else {
        lines.push(prefix + ": " + (Array.isArray(value) ? value.join(", ") : String(value)));
      }
    })(fields, "");
    return lines.join("\n");
  }
  function showDetail(k) {
    detail.replaceChildren();
    entry("decision", decisionHead(k));
    const acted = Q.acted[k] >= 0 ? fmt(Q.acted[k]) + " s" : "after the trial's end";
    entry("asked / acted", fmt(Q.t[k]) + " s / " + acted);
    entry("where", "(" + (Q.x[k] / 1000).toFixed(2) + ", " + (Q.y[k] / 1000).toFixed(2) + ") m");
    if (!Q.logged[k]) { entry("model", "no decision log given: only the recorded event and action"); return; }
    const infeasible = Q.infeasible[k] ? " (infeasible: degraded to UNINFORMED_SEARCH)" : "";
    entry("action", (Q.action[k] >= 0 ? Q.action_names[Q.action[k]] : "(pending)") + infeasible);
    const error = Q.error[k] ? ": " + Q.error[k] : "";
    entry("fallback", Q.fallback[k] ? Q.fallback[k] + error : "none (the model's answer was used)");
    const waited = Number(Q.wait[k]).toFixed(3);
    entry("latency", Number(Q.latency[k]).toFixed(3) + " s of wall clock; the robot waited " + waited + " s");
    entry("tokens", Q.tokens_in[k] + " in, " + Q.tokens_out[k] + " out");
    entry("rationale", Q.rationale[k] || "(none)");
    entry("answer", Q.answer[k] || "(no answer)");
    entry("prompt fields", promptFields(Q.prompt[k]));
  }
  function jumpTo(k) {
    setPlaying(false);
    selected = k;
    followed = Q.robot[k];
    frame = frameAt(Q.t[k]);
    simTime = D.times[frame];
    showDetail(k);
    render(frame);
  }
  function follow(r) { followed = r; render(frame); }
  function nearestRobot(i, cx, cy) {
    let best = -1, bestDistance = Math.max(12, 2.5 * D.robot_radius * scale);
    for (let r = 0; r < R; r++) {
      const j = i * R + r, d = Math.hypot(px(D.x[j]) - cx, py(D.y[j]) - cy);
      if (d < bestDistance) { best = r; bestDistance = d; }
    }
    return best;
  }
  canvas.addEventListener("click", (event) => {
    const box = canvas.getBoundingClientRect();
    const cx = (event.clientX - box.left) * canvas.width / box.width;
    const cy = (event.clientY - box.top) * canvas.height / box.height;
    follow(nearestRobot(frame, cx, cy));
  });

  function tick(now) {
    if (!playing) return;
    if (last !== null) simTime += (now - last) / 1000 * Number(speed.value);
    last = now;
    const shown = Math.min(F - 1, Math.max(0, countUpTo(D.times, simTime) - 1));
    if (shown !== frame) { frame = shown; render(frame); }
    if (frame >= F - 1) { setPlaying(false); return; }
    requestAnimationFrame(tick);
  }
  function setPlaying(on) {
    playing = on;
    button.textContent = on ? "pause" : "play";
    if (on) {
      if (frame >= F - 1) frame = 0;
      simTime = D.times[frame];
      last = null;
      requestAnimationFrame(tick);
    }
  }
  button.addEventListener("click", () => setPlaying(!playing));
  slider.addEventListener("input", () => {
    frame = Number(slider.value);
    simTime = D.times[frame];
    render(frame);
  });
  onlyFollowed.addEventListener("change", () => render(frame));
  document.addEventListener("keydown", (e) => {
    if (e.key === " ") { e.preventDefault(); setPlaying(!playing); }
    if (e.key === "ArrowRight") { frame = Math.min(F - 1, frame + 1); render(frame); }
    if (e.key === "ArrowLeft") { frame = Math.max(0, frame - 1); render(frame); }
  });
  const legend = $("legend");
  const keys = C.state_names.map((name, k) => [name, C.states[k], false]).concat([
    ["resource / carried", C.resource, false], ["pheromone (opacity = weight)", C.pheromone, false],
    [NN > 1 ? "nest (its number)" : "nest", C.nest, false],
  ].concat(NS.arrival_radius > 0 ? [["arrival zone", C.nest, true]] : [],
    NS.dynamic ? [["depot track", C.depot_track, false]] : [], [
    ["asking / just decided", C.decision, true], ["followed robot", C.focus, true],
  ]));
  for (const [name, colour, isRing] of keys) {
    const row = document.createElement("div");
    const key = document.createElement("span");
    key.className = "key";
    if (isRing) key.style.border = "2px solid " + colour; else key.style.background = colour;
    row.appendChild(key);
    row.appendChild(document.createTextNode(name));
    legend.appendChild(row);
  }
  slider.max = String(F - 1);
  render(0);
  globalThis.llmforageViewer = {
    data: D, render, aliveItems, activePheromones, deciding, frameAt, follow, jumpTo, nestsAt,
    robotPixel: (r) => [px(D.x[frame * R + r]), py(D.y[frame * R + r])],
    nestPixel: (k, i = frame) => [px(NS.x[i * NN + k]), py(NS.y[i * NN + k])],
    state: () => ({ frame, playing, followed, selected }),
  };
})();
"""

_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="__POLICY__">
<title>__TITLE__</title>
<style>
body { font: 14px sans-serif; margin: 12px; color: #222; }
#wrap { display: flex; gap: 16px; align-items: flex-start; }
canvas { border: 1px solid #ccc; cursor: pointer; }
#controls { margin-top: 8px; display: flex; gap: 8px; align-items: center; }
#slider { width: 420px; }
#info, #follow { font-family: monospace; white-space: pre-wrap; }
#side { width: 560px; }
#decisions { max-height: 300px; overflow-y: auto; margin: 0; padding-left: 0; list-style: none;
  border: 1px solid #ddd; font-size: 12px; }
.decision { padding: 3px 6px; border-bottom: 1px solid #eee; cursor: pointer; }
.decision:hover { background: #fff8e1; }
.decision.selected { background: #ffecb3; }
.why { color: #555; white-space: pre-wrap; overflow-wrap: anywhere; }
#detail { font-size: 12px; max-height: 340px; overflow-y: auto; margin: 0; }
#detail dt { font-weight: bold; margin-top: 4px; }
#detail dd { margin-left: 12px; font-family: monospace; white-space: pre-wrap; overflow-wrap: anywhere; }
h4 { margin: 10px 0 4px 0; }
.key { display: inline-block; width: 12px; height: 12px; border-radius: 6px; margin-right: 6px;
  box-sizing: border-box; vertical-align: middle; }
</style>
</head>
<body>
<h3>__TITLE__</h3>
<div id="wrap">
<div>
<canvas id="arena" width="640" height="640"></canvas>
<div id="controls">
<button id="play">play</button>
<input id="slider" type="range" min="0" max="0" value="0" aria-label="time">
<select id="speed" aria-label="speed">
<option value="5">5x</option><option value="10">10x</option><option value="30" selected>30x</option>
<option value="60">60x</option><option value="120">120x</option>
</select>
</div>
<div id="info"></div>
<div id="legend"></div>
</div>
<div id="side">
<h4>followed robot</h4>
<div id="follow"></div>
<h4 id="decisions-title">decisions</h4>
<label><input type="checkbox" id="only-followed"> only the followed robot</label>
<ol id="decisions"></ol>
<h4>selected decision</h4>
<dl id="detail"><dt>click a decision to see its prompt fields, answer and latency</dt></dl>
</div>
</div>
<script type="application/json" id="trajectory">__DATA__</script>
<script>__SCRIPT__</script>
</body>
</html>
"""


def content_policy(script: str) -> str:
    """Only the viewer's own script (by its SHA-256) runs, only inline styles apply, nothing is fetched."""
    digest = base64.b64encode(hashlib.sha256(script.encode("utf-8")).digest()).decode()
    return f"default-src 'none'; script-src 'sha256-{digest}'; style-src 'unsafe-inline'; base-uri 'none'"


def write_viewer(
    traj: Trajectory | str | Path,
    trial: int,
    path: str | Path,
    every: int = 1,
    max_frames: int | None = 3000,
    trail: float = 20.0,
    title: str | None = None,
    decisions: list[PlacedDecision] | None = None,
) -> Path:
    """Write one self-contained HTML file replaying ``trial`` of ``traj`` with its ``decisions``
    (``viz.decisions.trial_decisions``; by default the recording's own, without the model's text)."""
    traj = as_trajectory(traj)
    data = viewer_data(traj, trial, every=every, max_frames=max_frames, trail=trail, decisions=decisions)
    title = title or (
        f"llmforage replay · trial {data['trial']} · seed {data['seed']} · {data['robots']} robots · "
        f"{len(data['picked'])} resources · {data['arena']:g}×{data['arena']:g} m"
    )
    values = {
        "POLICY": content_policy(_SCRIPT),
        "TITLE": html.escape(title),
        "SCRIPT": _SCRIPT,
        "DATA": inert_json(data),
    }
    # One pass: a value that happens to contain a placeholder (model text can) is never substituted again.
    page = re.sub(r"__(POLICY|TITLE|SCRIPT|DATA)__", lambda m: values[m.group(1)], _PAGE)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(page, encoding="utf-8")
    return path
