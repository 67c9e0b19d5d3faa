"""What watching a run costs: render time of a ~300-picture GIF and MP4 of a 1200 s,
10-robot trial with its decisions, and the size of its self-contained HTML viewer.

The trial is the paper's training arena (8 x 8 m, 128 powerlaw), recorded every second, with LLM-Foraging's
decision points answered by a script (``llmforage.llm.scripted``) whose rationales are 180 characters, near
the 200 the prompt allows, so the viewer carries as much model text as a real run.  Prints one JSON object.

    .venv/bin/python benchmarks/watch_pictures.py [--pictures 300] [--out /tmp/watch-bench]
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

from llmforage.config.presets import paper_cell
from llmforage.experiments.runner import run_trials
from llmforage.llm.scripted import ScriptedBackend
from llmforage.policies.llm import LLMPolicy
from llmforage.viz.animate import animate
from llmforage.viz.decisions import trial_decisions
from llmforage.viz.html import write_viewer

RATIONALE_CHARS = 180


def long_rationale(request) -> tuple[str, str]:
    action = request.allowed[-1]
    text = f"{action.lower()} because the local density and pheromone weights suggest it; " * 4
    return action, text[:RATIONALE_CHARS]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pictures", type=int, default=300, help="pictures in the animations (about)")
    parser.add_argument("--out", type=Path, default=None, help="keep the files here")
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="watch-bench-"))
    out.mkdir(parents=True, exist_ok=True)

    cfg = paper_cell(10, 8.0, "powerlaw", duration=1200.0)
    policy = LLMPolicy(ScriptedBackend(long_rationale), latency="fixed:2")
    started = time.perf_counter()
    traj = run_trials(cfg, policy, 1, 7, record_every=10).trajectory
    simulated = time.perf_counter() - started
    decisions = trial_decisions(traj, 0, policy.records)
    n_frames = traj.poses.shape[0]
    every = max(1, math.floor((n_frames - 1) / args.pictures))
    report: dict = {
        "trial": {"robots": 10, "duration_s": 1200.0, "frames": n_frames, "decisions": len(decisions)},
        "simulate_s": round(simulated, 2),
    }
    for suffix in ("gif", "mp4"):
        started = time.perf_counter()
        path = animate(traj, 0, out / f"trial.{suffix}", every=every, max_frames=None, decisions=decisions)
        seconds = time.perf_counter() - started
        pictures = len(range(0, n_frames, every))
        report[suffix] = {
            "pictures": pictures,
            "render_s": round(seconds, 2),
            "ms_per_picture": round(1000 * seconds / pictures, 1),
            "bytes": path.stat().st_size,
            "path": str(path),
        }
    started = time.perf_counter()
    viewer = write_viewer(traj, 0, out / "trial.html", decisions=decisions)
    bare = write_viewer(traj, 0, out / "trial_without_log.html")
    report["viewer"] = {
        "write_s": round(time.perf_counter() - started, 3),
        "bytes": viewer.stat().st_size,
        "bytes_without_decision_log": bare.stat().st_size,
        "frames": n_frames,
        "path": str(viewer),
    }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
