"""The shipped GA-CPFA parameters: provenance, and better than CPFAExample on the training cell."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from llmforage.cli import DEFAULT_PARAMS
from llmforage.config import PARAM_BOUNDS, CPFAParams, load_params, paper_training_cell
from llmforage.experiments.runner import run_trials
from llmforage.policies.cpfa import CPFAPolicy
from llmforage.tuning import GASettings, run_ga


def test_shipped_file_loads_with_provenance():
    params = load_params(DEFAULT_PARAMS)
    for name, (lo, hi) in PARAM_BOUNDS.items():
        assert lo <= getattr(params, name) <= hi
    prov = tomllib.loads(DEFAULT_PARAMS.read_text())["provenance"]
    assert prov["seed"] == 0
    assert prov["complete"] is True
    assert prov["evaluations"] == 10 * 10 * 30
    assert len(prov["best_fitness_by_generation"]) == 30


def test_shipped_params_beat_the_reference_on_fresh_seeds():
    cell = paper_training_cell()
    seeds, first = 30, 5_000_000  # not seeds the GA saw
    tuned = run_trials(
        cell.model_copy(update={"params": load_params(DEFAULT_PARAMS)}), CPFAPolicy(), seeds, first
    )
    ref = run_trials(cell.model_copy(update={"params": CPFAParams()}), CPFAPolicy(), seeds, first)
    diff = np.array(tuned.deposited, dtype=float) - np.array(ref.deposited, dtype=float)
    lower = diff.mean() - 2.045 * diff.std(ddof=1) / math.sqrt(seeds)
    assert lower > 0, (diff.mean(), lower)


def test_warm_start_puts_the_reference_genome_in_the_first_generation():
    seen: list[np.ndarray] = []

    def evaluator(genomes, seeds):
        seen.append(np.array(genomes))
        return np.zeros((len(genomes), len(seeds)))

    run_ga(GASettings(population=4, generations=1, trials=1, seed=1, warm_start=True), evaluator)
    assert np.allclose(seen[0][0], CPFAParams().as_array())
    seen.clear()
    run_ga(GASettings(population=4, generations=1, trials=1, seed=1), evaluator)
    cold = seen[0]
    assert not np.any(np.all(np.isclose(cold, CPFAParams().as_array()), axis=1))


@pytest.mark.slow
def test_per_config_tuning_writes_one_file_per_paper_cell(tmp_path):
    from typer.testing import CliRunner

    from llmforage.cli import app

    res = CliRunner().invoke(
        app,
        ["tune", "--per-config", "--population", "2", "--generations", "1", "--trials", "1",
         "--duration", "5", "--seed", "1", "--out", str(tmp_path), "--workers", "2"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    files = sorted(tmp_path.rglob("*.toml"))
    assert len(files) == 36
    labels = {tomllib.loads(f.read_text())["provenance"].get("label", f.stem) for f in files}
    assert len(labels) == 36
