"""The command line: output contracts (--json), bad input (exit 2, nothing written), records, tune."""

from __future__ import annotations

import json
import re
import tomllib

import numpy as np
import pytest
from typer.testing import CliRunner

from cli_checks import assert_refused
from llmforage.cli import app
from llmforage.engine.trajectory import Trajectory

runner = CliRunner()


def invoke(*args: str):
    return runner.invoke(app, list(args), catch_exceptions=False)


def test_run_json_prints_one_object_with_seeds_and_summary():
    res = invoke("run", "--trials", "3", "--seed", "5", "--duration", "60", "--json")
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)  # stdout holds the JSON object and nothing else
    assert [t["seed"] for t in data["trials"]] == [5, 6, 7]
    deposited = [t["deposited"] for t in data["trials"]]
    assert data["summary"]["mean"] == pytest.approx(np.mean(deposited))
    assert data["summary"]["n"] == 3
    assert data["config"]["resources"]["count"] == 128  # the paper's count for the default 8 m arena


def test_run_profile_json_carries_where_the_time_goes():
    res = invoke(
        "run", "--robot", "footbot", "--arena", "10", "--trials", "2", "--seed", "1", "--duration", "300",
        "--profile", "--json",
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    profile = json.loads(res.stdout)["profile"]
    shares = profile["frac_time_state"]
    assert set(shares) == {"DEPARTING", "SEARCHING", "RETURNING", "WAITING", "SURVEYING"}
    assert sum(v["mean"] for v in shares.values()) == pytest.approx(1.0, abs=1e-6)
    assert shares["SURVEYING"]["mean"] > 0  # the reference controller surveys after every pickup
    wheels = profile["frac_time_wheels"]
    assert sum(wheels[w]["mean"] for w in ("zero", "turn", "forward")) == pytest.approx(1.0, abs=1e-6)
    measures = (
        "completed_trips_per_robot",
        "survey_time_per_pickup_s",
        "nest_dwell_after_arrival_mean_s",
        "time_to_first_pickup_s_mean_over_robots",
        "give_ups_total",
        "pheromones_laid_total",
    )
    for key in measures:
        assert profile[key]["mean"] is not None, key
    assert profile["per_trip_type"]["pheromone"]["mean_time_s"]["SEARCHING"]["mean"] is not None
    assert profile["trials"] == 2


def test_run_profile_table_and_the_continuous_controller():
    res = invoke("run", "--trials", "2", "--seed", "3", "--duration", "120", "--profile")
    assert res.exit_code == 0, res.output
    assert "behaviour profile" in res.output and "survey time per pickup" in res.output
    ref = json.loads(invoke("run", "--trials", "2", "--seed", "3", "--duration", "300", "--json").stdout)
    cont = json.loads(
        invoke(
            "run", "--trials", "2", "--seed", "3", "--duration", "300", "--json", "--controller", "continuous"
        ).stdout
    )
    assert ref["config"]["controller"] == "reference" and cont["config"]["controller"] == "continuous"
    # the idealised controller never stops to plan, survey or avoid: it forages far more
    assert cont["summary"]["mean"] > 1.3 * ref["summary"]["mean"]


def test_run_is_reproducible_from_the_printed_seed():
    first = json.loads(invoke("run", "--trials", "2", "--duration", "60", "--json").stdout)
    again = json.loads(
        invoke("run", "--trials", "2", "--duration", "60", "--json", "--seed", str(first["base_seed"])).stdout
    )
    assert [t["deposited"] for t in first["trials"]] == [t["deposited"] for t in again["trials"]]


@pytest.mark.parametrize(("arena", "expected"), [("6", 64), ("8", 128), ("10", 256)], ids=["6m", "8m", "10m"])
def test_resources_default_to_the_papers_count(arena, expected):
    res = invoke("run", "--arena", arena, "--trials", "1", "--duration", "1", "--json", "--seed", "0")
    assert json.loads(res.stdout)["config"]["resources"]["count"] == expected


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--robots", "0"], "trial.robots"),
        (["--distribution", "spiral"], "resources.distribution"),
        (["--arena", "3", "--resources", "5000"], "resources.count = 5000"),
        (["--tick", "0.3"], "trial.tick"),
        (["--duration", "-1"], "trial.duration"),
        (["--policy", "oracle"], "--policy"),
        (["--params", "paper-protocol-7"], "paper-protocol-4"),
        (["--policy", "llm", "--latency", "sometimes"], "--latency"),
        (["--robot", "roomba"], "robot"),
        (["--controller", "teleport"], "controller"),
    ],
)
def test_bad_input_exits_2_with_the_field_and_writes_nothing(tmp_path, args, needle):
    record = tmp_path / "run.npz"
    res = invoke("run", "--trials", "1", "--duration", "10", "--record", str(record), *args)
    assert_refused(res, needle, record)


def test_unknown_key_in_config_file(tmp_path):
    cfg = tmp_path / "bad.toml"
    cfg.write_text("[arena]\nsize = 8\nwals = true\n")
    res = invoke("run", "--config", str(cfg))
    assert res.exit_code == 2
    assert "arena.wals: unknown key" in res.stderr


def test_config_file_and_params_file(tmp_path):
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(
        '[arena]\nsize = 6\n[resources]\ndistribution = "random"\ncount = 40\n[trial]\nrobots = 3\n'
    )
    params = tmp_path / "params.toml"
    params.write_text("[params]\np_s = 0.9\np_r = 0.0\n")
    res = invoke("run", "--config", str(cfg), "--params", str(params), "--trials", "1", "--duration", "30",
                 "--json", "--seed", "1")  # fmt: skip
    data = json.loads(res.stdout)
    assert data["config"]["resources"] == {
        **data["config"]["resources"],
        "count": 40,
        "distribution": "random",
    }
    assert data["config"]["trial"]["robots"] == 3
    assert data["config"]["params"]["p_s"] == 0.9
    bad = tmp_path / "bad_params.toml"
    bad.write_text("[params]\np_s = 1.5\n")
    res = invoke("run", "--params", str(bad))
    assert res.exit_code == 2
    assert "params.p_s" in res.stderr and "[0, 1]" in res.stderr


@pytest.mark.parametrize("name", ["paper-protocol-3", "cpfa-example", "shipped"])
def test_params_by_name(name):
    from llmforage.config import CPFAParams, load_params
    from llmforage.config.named_params import SHIPPED_PARAMS, protocol_params_path

    expected = {
        "paper-protocol-3": load_params(protocol_params_path(3)),
        "cpfa-example": CPFAParams(),
        "shipped": load_params(SHIPPED_PARAMS),
    }[name]
    res = invoke("run", "--params", name, "--trials", "1", "--duration", "5", "--json", "--seed", "0")
    assert res.exit_code == 0, res.stderr
    assert json.loads(res.stdout)["config"]["params"] == expected.model_dump()


def test_record_writes_a_trajectory_that_loads(tmp_path):
    record = tmp_path / "traj.npz"
    res = invoke("run", "--trials", "2", "--duration", "30", "--seed", "3", "--record", str(record),
                 "--record-every", "5", "--json")  # fmt: skip
    assert res.exit_code == 0
    traj = Trajectory.load(record)
    assert traj.poses.shape[:3] == (30 * 10 // 5 + 1, 2, 6)
    assert list(traj.seeds) == [3, 4]


def test_footbot_preset_runs_as_the_library_runs_it():
    from llmforage import policies
    from llmforage.config import SimConfig
    from llmforage.experiments.runner import run_trials

    res = invoke("run", "--robot", "footbot", "--arena", "10", "--resources", "256", "--trials", "1",
                 "--duration", "120", "--json", "--seed", "0")  # fmt: skip
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout)
    config = data["config"]
    assert (config["robot"], config["arena"]["size"], config["resources"]["count"]) == ("footbot", 10.0, 256)
    trial = data["trials"][0]
    assert trial["seed"] == 0 and trial["deposited"] == sum(trial["deposits_by_robot"])
    assert trial["deposited"] + trial["remaining"] + trial["carried"] == 256
    # the command runs what the library runs for the configuration it reports
    cpfa = policies.build({"kind": "cpfa"})
    expected = run_trials(SimConfig.model_validate(config), cpfa, 1, 0).trials[0]
    assert trial["deposited"] == expected.deposited
    assert trial["deposits_by_robot"] == expected.deposits_by_robot


def test_layout_draws_the_seeds_arena_in_three_panels(tmp_path):
    from matplotlib.image import imread

    pictures = {}
    for seed in (1, 1, 2):
        out = tmp_path / f"layout{len(pictures)}.png"
        res = invoke("layout", "--arena", "6", "--seed", str(seed), "--out", str(out))
        assert res.exit_code == 0, res.output
        assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        pictures[len(pictures)] = imread(out)
    first, again, other = pictures.values()
    height, width = first.shape[:2]
    assert width > 2.5 * height  # the three distributions side by side
    assert np.array_equal(first, again)  # a seed's layout is its own
    assert not np.array_equal(first, other)  # another seed places other resources


def test_tune_writes_params_the_run_command_accepts(tmp_path):
    res = invoke("tune", "--population", "4", "--generations", "2", "--trials", "2", "--duration", "60",
                 "--seed", "3", "--out", str(tmp_path))  # fmt: skip
    assert res.exit_code == 0, res.output
    params = tmp_path / "ga_cpfa.toml"
    data = tomllib.loads(params.read_text())
    assert data["provenance"]["seed"] == 3
    assert "Gazebo" in res.stdout
    run = invoke("run", "--params", str(params), "--trials", "1", "--duration", "10", "--json")
    assert json.loads(run.stdout)["config"]["params"]["p_s"] == pytest.approx(data["params"]["p_s"])


def test_tune_rejects_bad_settings():
    res = invoke("tune", "--population", "1")
    assert res.exit_code == 2
    assert "population" in res.stderr


# --- sweep, report, export ------------------------------------------------------------------------------

SWEEP = """
[experiment]
name = "cli"
trials = 2
duration = 60.0

[grid]
robots = [4]
arenas = [6.0]
distributions = ["random", "clustered"]

[[policies]]
name = "GA-CPFA"
kind = "cpfa"

[[policies]]
name = "rules"
kind = "rules"
"""


def test_sweep_report_export_end_to_end(tmp_path):
    exp = tmp_path / "exp.toml"
    exp.write_text(SWEEP)
    store = tmp_path / "runs" / "cli.sqlite"
    res = invoke("sweep", str(exp), "--store", str(store), "--executor", "inline", "--json")
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["trials"] == 8 and summary["trials_failed"] == 0 and summary["new_store"]
    again = json.loads(
        invoke("sweep", str(exp), "--store", str(store), "--executor", "inline", "--json").stdout
    )
    assert again["tasks_skipped"] == again["tasks"] == 4
    rep = invoke("report", str(store), "--out", str(tmp_path / "rep"), "--json")
    assert rep.exit_code == 0, rep.output
    files = json.loads(rep.stdout)["files"]
    assert {"boxplot", "curves", "cells", "totals", "team_size", "report"} <= set(files)
    assert all((tmp_path / "rep" / f).exists() for f in ("report.md", "boxplot.png", "cells.csv"))
    exp_out = invoke("export", str(store), "--out", str(tmp_path / "pq"))
    assert exp_out.exit_code == 0, exp_out.output
    import pyarrow.parquet as pq

    trials = pq.read_table(tmp_path / "pq" / "trials.parquet")
    assert trials.num_rows == 8 and "deposited" in trials.column_names
    assert pq.read_table(tmp_path / "pq" / "cells.parquet").num_rows == 2


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["sweep", "{dir}/nope.toml"], "no such experiment file"),
        (["sweep", "{exp}", "--executor", "gpu"], "--executor"),
        (["sweep", "{exp}", "--workers", "0"], "--workers"),
        (["sweep", "{bad}"], "experiment.speed"),
        (["report", "{dir}/none.sqlite"], "no such results store"),
        (["export", "{dir}/none.sqlite"], "no such results store"),
    ],
)
def test_sweep_report_export_bad_input_exit_2_and_write_nothing(tmp_path, args, needle):
    exp = tmp_path / "exp.toml"
    exp.write_text(SWEEP)
    bad = tmp_path / "bad.toml"
    bad.write_text(SWEEP.replace("trials = 2", "trials = 2\nspeed = 3"))
    before = set(tmp_path.rglob("*"))
    argv = [a.format(dir=tmp_path, exp=exp, bad=bad) for a in args]
    res = invoke(*argv, "--store", str(tmp_path / "s.sqlite")) if argv[0] == "sweep" else invoke(*argv)
    assert res.exit_code == 2, res.output
    assert needle in res.output
    assert set(tmp_path.rglob("*")) == before


def test_sweep_refuses_a_store_of_another_experiment(tmp_path):
    exp = tmp_path / "exp.toml"
    exp.write_text(SWEEP)
    store = tmp_path / "s.sqlite"
    assert invoke("sweep", str(exp), "--store", str(store), "--executor", "inline").exit_code == 0
    exp.write_text(SWEEP.replace("duration = 60.0", "duration = 30.0"))
    res = invoke("sweep", str(exp), "--store", str(store), "--executor", "inline")
    assert res.exit_code == 2 and "--new" in res.output
    assert invoke("sweep", str(exp), "--store", str(store), "--executor", "inline", "--new").exit_code == 0


def test_run_preset_is_the_named_configuration_and_options_override_it():
    result = invoke(
        "run", "--preset", "swarm-1k", "--duration", "5", "--trials", "1", "--seed", "3", "--json"
    )
    assert result.exit_code == 0, result.output
    cfg = json.loads(result.stdout)["config"]
    assert (cfg["robot"], cfg["arena"]["size"], cfg["resources"]["count"]) == ("footbot", 64.55, 16000)
    assert (
        cfg["trial"]["robots"] == 1000 and cfg["trial"]["duration"] == 5.0 and cfg["trial"]["start"] == "edge"
    )
    assert cfg["nests"]["count"] == 169 and cfg["nests"]["dynamic"]
    # the dynamic MPFA's reference parameters for random items, not the shipped GA parameters
    assert cfg["params"]["p_s"] == pytest.approx(0.762031074299)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (("--preset", "swarm-2k"), "--preset = 'swarm-2k'; allowed: cpfa-example"),
        (("--preset", "swarm-1k", "--config", "x.toml"), "--preset and --config"),
    ],
)
def test_run_preset_errors_exit_2(args, message, tmp_path):
    (tmp_path / "x.toml").write_text("")
    result = runner.invoke(
        app, ["run", *args, "--trials", "1"], catch_exceptions=False, env={"COLUMNS": "200"}
    )
    assert result.exit_code == 2
    assert message in result.output


# --- the first run of an install compiles the engine's kernels, and says so ------------------------------


def test_a_run_without_compiled_kernels_says_it_compiles_them_once_and_how_long_it_took(
    tmp_path, monkeypatch
):
    from llmforage.experiments import warmup

    args = ("run", "--trials", "1", "--duration", "5", "--seed", "1", "--json")
    cached = invoke(*args)
    assert warmup.kernels_cached() and "compil" not in cached.stderr  # the suite's kernels are compiled
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "fresh"))  # a fresh install's empty cache
    assert not warmup.kernels_cached()
    fresh = invoke(*args)
    assert fresh.exit_code == 0, fresh.output
    told = " ".join(fresh.stderr.split())
    assert "compiling the engine's kernels once (about 3 to 5 minutes on 2 cores" in told
    assert re.search(r"engine kernels compiled in \d+\.\d s", told), told
    assert (
        json.loads(fresh.stdout)["trials"][0]["deposited"]
        == json.loads(cached.stdout)["trials"][0]["deposited"]
    )


def test_demo_reports_the_kernels_time_apart_from_each_policys(tmp_path):
    out = tmp_path / "demo"
    res = invoke("demo", "--no-llm", "--out", str(out), "--trials", "1", "--duration", "30", "--seed", "3")
    assert res.exit_code == 0, res.output
    told = " ".join(res.stderr.split())
    assert re.search(r"engine kernels loaded from the cache in \d+\.\d s", told), told
    assert re.search(r"cpfa: ran in \d+\.\d s rules: ran in \d+\.\d s", told), told
    assert told.index("engine kernels") < told.index("cpfa: ran in")
    report = json.loads((out / "demo.json").read_text())
    assert set(report["policies"]) == {"cpfa", "rules"} and report["base_seed"] == 3
    printed = " ".join(res.stdout.split())
    for name, numbers in report["policies"].items():
        label = {"cpfa": "GA-CPFA", "rules": "rules"}[name]
        assert f"{label} │ {numbers['deposited'][0]} │" in printed
    assert {"boxplot", "layout", "animation", "viewer"} <= set(report["files"])


def test_the_kernels_of_a_big_batch_are_checked_apart_from_one_trials(tmp_path, monkeypatch):
    """A batch big enough to run its trials in parallel calls a kernel that one trial never compiles: a
    cache holding only one trial's kernels is not ready for it (the command says it compiles)."""
    import numba

    from llmforage.config import paper_training_cell
    from llmforage.experiments import warmup

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "fresh"))
    cfg = paper_training_cell()
    folder = warmup.kernel_cache_folder()
    folder.mkdir(parents=True)
    (folder / "driver.advance_serial-131.py311.nbi").write_bytes(b"")
    assert warmup.kernels_cached() and warmup.kernels_cached(cfg, 1)
    assert warmup.entry_kernel(cfg, 1) == "driver.advance_serial"
    if numba.get_num_threads() > 1:
        assert warmup.entry_kernel(cfg, 64) == "driver.advance_parallel"
        assert not warmup.kernels_cached(cfg, 64)
    (folder / "driver.advance_parallel-166.py311.nbi").write_bytes(b"")
    assert warmup.kernels_cached(cfg, 64)
