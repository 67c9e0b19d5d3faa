"""The shipped GA-CPFA parameters: provenance, and better than CPFAExample on the training cell; the paper
protocol's cold GA runs and the per-configuration GA files (docs/data.md, "Which GA-CPFA is which")."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest

from llmforage.cli import DEFAULT_PARAMS
from llmforage.config import PARAM_BOUNDS, CPFAParams, load_params, paper_training_cell
from llmforage.config.models import SimConfig
from llmforage.config.named_params import PER_CONFIG_DIR, PROTOCOL_SEEDS, named_params, protocol_params_path
from llmforage.experiments.runner import run_trials
from llmforage.policies.cpfa import CPFAPolicy
from llmforage.tuning import GASettings, run_ga
from llmforage.tuning.output import toml_ready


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


@pytest.mark.parametrize("seed", PROTOCOL_SEEDS)
def test_protocol_files_are_the_papers_cold_ga(seed):
    path = protocol_params_path(seed)
    assert named_params(f"paper-protocol-{seed}") == load_params(path)
    prov = tomllib.loads(path.read_text())["provenance"]
    assert prov["seed"] == seed and prov["complete"] is True
    assert prov["ga"] == {**GASettings.paper(seed=seed).model_dump(mode="json"), "seed": seed}
    assert prov["ga"]["warm_start"] is False  # a random first population, as the paper's GA
    # the stored cell is the training cell (sections added since it was written take their defaults)
    assert SimConfig.model_validate(prov["training"]) == paper_training_cell()
    assert set(prov["training"]) <= set(toml_ready(paper_training_cell()))
    assert len(prov["best_fitness_by_generation"]) == 30
    assert prov["best_fitness"] == prov["best_fitness_by_generation"][-1]


def test_the_shipped_per_config_files_are_one_warm_started_ga_per_paper_cell():
    from llmforage.tuning import paper_cells

    files = {p.stem: p for p in PER_CONFIG_DIR.glob("*.toml")}
    cells = dict(paper_cells())
    assert set(files) == set(cells)
    for label, path in files.items():
        prov = tomllib.loads(path.read_text())["provenance"]
        assert prov["extra"]["label"] == label and prov["complete"] is True
        assert prov["ga"] == {**GASettings.paper(seed=0, warm_start=True).model_dump(mode="json"), "seed": 0}
        trained = cells[label].model_copy(
            update={"trial": cells[label].trial.model_copy(update={"duration": 720.0})}
        )
        assert SimConfig.model_validate(prov["training"]) == trained
    # on the training cell it is the shipped GA: the same settings, seed and cell give the same parameters
    assert load_params(files[paper_training_cell().label()]) == load_params(DEFAULT_PARAMS)


@pytest.mark.slow
def test_per_config_tuning_writes_one_file_per_paper_cell(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    import llmforage.cli.tune as tune_command
    from llmforage.cli import app
    from llmforage.cli.kernels import ensure_kernels
    from llmforage.config import SimConfig

    warmed = []
    # the kernels are warmed once, on a configuration (a cell is a (label, config) pair)
    monkeypatch.setattr(
        tune_command, "ensure_kernels", lambda cfg, **kw: warmed.append(cfg) or ensure_kernels(cfg)
    )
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
    assert len(warmed) == 1 and isinstance(warmed[0], SimConfig)
