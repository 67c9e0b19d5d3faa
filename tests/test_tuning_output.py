"""GA outputs (params TOML, fitness plot), the eq. 1 cost model and per-cell tuning (llmforage.tuning)."""

from __future__ import annotations

import math
import tomllib
from concurrent.futures import ThreadPoolExecutor

import pytest

import llmforage
from llmforage.config import CPFAParams, load_params, paper_training_cell
from llmforage.config.models import PARAM_NAMES
from llmforage.tuning import (
    PAPER_GAZEBO_HOURS,
    GASettings,
    cost_comparison,
    format_cost_comparison,
    gazebo_hours,
    paper_cells,
    run_ga,
    settings_gazebo_hours,
    tune_many,
    write_params_file,
)
from llmforage.tuning.synthetic import NoisyQuadratic
from llmforage.viz.fitness import plot_fitness

noisy_quadratic = NoisyQuadratic()


def small(**overrides) -> GASettings:
    return GASettings(
        **{"population": 8, "generations": 6, "trials": 3, "duration": 60.0, "seed": 7, **overrides}
    )


@pytest.fixture(scope="module")
def result():
    return run_ga(small(), noisy_quadratic)


# --- params file --------------------------------------------------------------------------------------


def test_params_file_round_trips_through_load_params(tmp_path, result):
    path = write_params_file(
        tmp_path / "tuned.toml", result, small(), paper_training_cell().model_dump(), extra={"note": "test"}
    )
    loaded = load_params(path)
    assert isinstance(loaded, CPFAParams)
    assert loaded == result.best_params  # exact: TOML floats are written with repr precision


def test_params_file_provenance(tmp_path, result):
    training = paper_training_cell()
    path = write_params_file(tmp_path / "tuned.toml", result, small(), training, extra={"label": "train"})
    document = tomllib.loads(path.read_text())
    assert set(document["params"]) == set(PARAM_NAMES)
    provenance = document["provenance"]
    assert provenance["llmforage_version"] == llmforage.__version__
    assert provenance["seed"] == 7
    assert provenance["ga"] == {**small().model_dump(mode="json")}
    assert provenance["training"]["trial"]["robots"] == 6
    assert "seed" not in provenance["training"]["trial"]  # None has no TOML form
    assert provenance["best_fitness_by_generation"] == result.best_fitness_by_generation
    assert provenance["mean_fitness_by_generation"] == result.mean_fitness_by_generation
    assert provenance["trial_seeds_by_generation"] == result.seeds_by_generation
    assert provenance["evaluations"] == result.evaluations
    assert provenance["wall_time_s"] == result.wall_time_s
    assert provenance["gazebo_hours_eq1"] == pytest.approx(60.0 * 3 * 8 * 6 / 3600)
    assert provenance["extra"] == {"label": "train"}
    assert provenance["created"].tzinfo is not None


def test_unseeded_settings_write_the_drawn_seed(tmp_path):
    unseeded = run_ga(small(seed=None, generations=1), noisy_quadratic)
    path = write_params_file(tmp_path / "p.toml", unseeded, small(seed=None, generations=1), {})
    assert tomllib.loads(path.read_text())["provenance"]["ga"]["seed"] == unseeded.seed


def test_fitness_plot_is_a_png(tmp_path, result):
    path = plot_fitness(result, tmp_path / "plots" / "fitness.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


# --- cost model (eq. 1) -------------------------------------------------------------------------------


def test_cost_model_gives_the_papers_600_hours():
    assert gazebo_hours(12 * 60, 10, 10, 30) == pytest.approx(600.0)
    assert settings_gazebo_hours(GASettings.paper()) == pytest.approx(600.0)
    assert math.isclose(PAPER_GAZEBO_HOURS, 600.0)
    # re-tuning every one of the 36 cells (paper Sec. 6)
    assert settings_gazebo_hours(GASettings.paper(), cells=36) == pytest.approx(21_600.0)
    assert gazebo_hours(720, 10, 10, 30, real_time_factor=2.0) == pytest.approx(300.0)


def test_cost_comparison_speedup():
    comparison = cost_comparison(GASettings.paper(), wall_time_s=360.0)
    assert comparison.gazebo_hours == pytest.approx(600.0)
    assert comparison.speedup == pytest.approx(6000.0)
    assert comparison.evaluations == 3000
    text = format_cost_comparison(GASettings.paper(), 360.0)
    assert "600.0 h" in text and "6,000x" in text and "6.0 min" in text
    assert math.isinf(cost_comparison(GASettings.paper(), 0.0).speedup)
    with pytest.raises(ValueError):
        cost_comparison(GASettings.paper(), -1.0)


# --- tune_many ----------------------------------------------------------------------------------------


def offset_factory(config):
    """An evaluator per cell: the cell's 'bonus' shifts the scores, so cells are told apart."""
    bonus = float(config["bonus"])
    return lambda genomes, seeds: noisy_quadratic(genomes, seeds) + bonus


CELLS = [("a", {"bonus": 0.0}), ("b", {"bonus": 5.0}), ("c", {"bonus": 10.0})]


def test_tune_many_serial_and_threaded_agree(tmp_path):
    settings = small(generations=3)
    serial = tune_many(CELLS, settings, offset_factory, out_dir=tmp_path / "serial", plot=plot_fitness)
    with ThreadPoolExecutor(max_workers=3) as pool:
        threaded = tune_many(CELLS, settings, offset_factory, executor=pool, out_dir=tmp_path / "threaded")
    assert list(serial) == ["a", "b", "c"] == list(threaded)
    for label in serial:
        assert serial[label].name == f"{label}.toml"
        assert load_params(serial[label]) == load_params(threaded[label])
        assert (tmp_path / "serial" / f"{label}.png").exists()
        provenance = tomllib.loads(serial[label].read_text())["provenance"]
        assert provenance["extra"]["label"] == label
    # the same GA settings (seed included) on every cell: a constant bonus changes no decision
    a, c = (tomllib.loads(serial[k].read_text())["provenance"] for k in ("a", "c"))
    assert [x + 10.0 for x in a["best_fitness_by_generation"]] == pytest.approx(
        c["best_fitness_by_generation"]
    )
    assert load_params(serial["a"]) == load_params(serial["c"])


def test_tune_many_resumes_finished_cells_without_evaluating(tmp_path):
    settings = small(generations=2)
    tune_many(CELLS[:1], settings, offset_factory, out_dir=tmp_path)

    def exploding_factory(config):
        def evaluate(genomes, seeds):
            raise AssertionError("a finished cell was evaluated again")

        return evaluate

    paths = tune_many(CELLS[:1], settings, exploding_factory, out_dir=tmp_path, resume=True)
    assert paths["a"].exists()


def test_tune_many_gives_sim_config_cells_the_ga_duration(tmp_path):
    durations = []

    def factory(config):
        durations.append(config.trial.duration)
        return noisy_quadratic

    cells = paper_cells()[:2]
    assert cells[0][0] == "4r-6m-64-clustered" and cells[0][1].trial.duration == 1200.0
    tune_many(cells, small(generations=1, duration=720.0), factory, out_dir=tmp_path)
    assert durations == [720.0, 720.0]
    training = tomllib.loads((tmp_path / "4r-6m-64-clustered.toml").read_text())["provenance"]["training"]
    assert training["trial"]["duration"] == 720.0 and training["arena"]["size"] == 6.0


def test_tune_many_rejects_bad_labels(tmp_path):
    with pytest.raises(ValueError, match="duplicate"):
        tune_many([("a", {}), ("a", {})], small(), offset_factory, out_dir=tmp_path)
    with pytest.raises(ValueError, match="label"):
        tune_many([("../x", {})], small(), offset_factory, out_dir=tmp_path)


def test_results_of_a_cell_equal_a_direct_run(tmp_path):
    paths = tune_many(CELLS[:1], small(generations=3), offset_factory, out_dir=tmp_path)
    direct = run_ga(small(generations=3), offset_factory({"bonus": 0.0}))
    provenance = tomllib.loads(paths["a"].read_text())["provenance"]
    assert provenance["best_fitness_by_generation"] == direct.best_fitness_by_generation
