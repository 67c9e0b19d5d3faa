"""The team-size curve (issue 11: experiments.teamsize, viz.teamsize, ``llmforage teamsize``) and the nest
measures where a user reads them: the curve's numbers against trials run alone, its files, its bad input
(exit 2, nothing written) and ``run --profile`` (the sweep report's nest table: test_report).
"""

from __future__ import annotations

import json
import statistics

import pytest
from PIL import Image
from typer.testing import CliRunner

from cli_checks import assert_refused
from llmforage.cli import app
from llmforage.config import footbot_example, merge
from llmforage.engine.sim import Simulation
from llmforage.policies.cpfa import CPFAPolicy

runner = CliRunner()


def invoke(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


def _strict(text: str):
    def refuse(name: str):
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def curve(tmp_path_factory):
    out = tmp_path_factory.mktemp("teamsize") / "curve"
    res = invoke(
        "teamsize", "--sizes", "5,14", "--trials", "2", "--seed", "40", "--duration", "90", "--out", str(out)
    )
    assert res.exit_code == 0, res.output
    return out, res


def test_teamsize_writes_the_curve_and_its_picture(curve):
    out, res = curve
    data = _strict((out / "teamsize.json").read_text())
    assert [s["robots"] for s in data["sizes"]] == [5, 14]
    assert data["setup"]["arena_m"] == 10.0 and data["setup"]["resources"] == 256
    assert data["setup"]["distribution"] == "powerlaw" and data["setup"]["duration_s"] == 90.0
    for size in data["sizes"]:
        assert size["seeds"] == [40, 41]
        deposits = size["deposits"]
        assert size["deposits_mean"] == pytest.approx(statistics.fmean(deposits))
        assert size["deposits_sd"] == pytest.approx(statistics.stdev(deposits))
        assert size["deposits_per_robot_mean"] == pytest.approx(statistics.fmean(deposits) / size["robots"])
        assert size["nest"]["queue_within_1m_max"]["mean"] <= size["robots"]
        assert len(size["nest_series"]["queue_within_1m"]["mean"]) == 9  # 90 s in 10 s bins
    with Image.open(out / "teamsize.png") as image:
        assert image.format == "PNG" and image.width > 400 and image.height > 400
    assert "team-size curve" in res.output


def test_a_mixed_batch_gives_each_size_the_trials_it_would_have_alone(curve):
    out, _ = curve
    data = _strict((out / "teamsize.json").read_text())
    for size in data["sizes"]:
        cfg = merge(footbot_example(duration=90.0), trial={"robots": size["robots"]})
        alone = Simulation([cfg] * 2, size["seeds"])
        results = alone.run(CPFAPolicy())
        assert size["deposits"] == [r.deposited for r in results]
        queue = statistics.fmean(r.nest["queue_within_1m_mean"] for r in results)
        assert size["nest"]["queue_within_1m_mean"]["mean"] == pytest.approx(queue, rel=1e-12)


#: case -> (the options given, what the message must say)
BAD_INPUT = {
    "size zero": (["--sizes", "0,6"], "--sizes"),
    "size above trial.robots": (["--sizes", "6,20000"], "[1, 10000]"),
    "size not a number": (["--sizes", "6,six"], "--sizes"),
    "size repeated": (["--sizes", "6,6"], "repeated"),
    "no sizes": (["--sizes", ""], "--sizes"),
    "no trials": (["--trials", "0"], "--trials"),
    "negative duration": (["--duration", "-5"], "--duration"),
    "negative seed": (["--seed", "-1"], "--seed"),
    "tick not dividing 0.5 s": (["--tick", "0.3"], "trial.tick: must divide the 0.5 s"),
    "unknown start": (["--start", "ring"], "--start = 'ring'; allowed: nest, edge"),
}


@pytest.mark.parametrize(("args", "needle"), list(BAD_INPUT.values()), ids=list(BAD_INPUT))
def test_bad_input_exits_2_naming_the_option_and_writes_nothing(tmp_path, args, needle):
    out = tmp_path / "curve"
    res = invoke("teamsize", "--trials", "1", "--duration", "10", "--out", str(out), *args)
    assert_refused(res, needle, out)


def test_teamsize_tick_and_start_reach_the_trials(tmp_path):
    out = tmp_path / "curve"
    res = invoke("teamsize", "--sizes", "8", "--trials", "1", "--seed", "4", "--duration", "30", "--tick",
                 "0.0625", "--start", "edge", "--out", str(out))  # fmt: skip
    assert res.exit_code == 0, res.output
    data = _strict((out / "teamsize.json").read_text())
    assert data["setup"]["tick_s"] == 0.0625 and data["setup"]["start"] == "edge"
    cfg = merge(footbot_example(duration=30.0), trial={"robots": 8, "tick": 0.0625, "start": "edge"})
    assert data["sizes"][0]["deposits"] == [Simulation(cfg, [4]).run(CPFAPolicy())[0].deposited]


def test_run_profile_prints_the_nest_measures():
    res = invoke("run", "--robot", "footbot", "--robots", "8", "--trials", "2", "--seed", "3", "--duration",
                 "60", "--profile", "--json")  # fmt: skip
    assert res.exit_code == 0, res.output
    nest = json.loads(res.stdout)["profile"]["nest"]
    assert nest["queue_within_1m_max"]["mean"] == 8  # a foot-bot team starts in a grid at the nest
    assert sum(v["mean"] for v in nest["robot_time_frac_by_distance"].values()) == pytest.approx(1.0)
    table = invoke(
        "run", "--robot", "footbot", "--trials", "1", "--seed", "3", "--duration", "60", "--profile"
    )
    assert "nest: robots within 1 m (mean)" in table.output
    assert "avoidance active at 0-1m from the nest" in table.output
