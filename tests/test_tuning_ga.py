"""The GA of llmforage.tuning (paper Sec. 5.1; spec/cpfa.md "GA") with synthetic injected evaluators."""

from __future__ import annotations

import dataclasses
import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from hypothesis import HealthCheck, given
from hypothesis import settings as hyp_settings
from hypothesis import strategies as st
from pydantic import ValidationError

from llmforage.config.models import PARAM_BOUNDS, PARAM_NAMES, CPFAParams
from llmforage.tuning import (
    CheckpointError,
    ExecutorEvaluator,
    GASettings,
    generation_seeds,
    run_ga,
)
from llmforage.tuning.operators import (
    LOWER,
    UPPER,
    CPFAInitialSampling,
    CPFAProblem,
    ReflectedGaussianMutation,
    reflect_into,
)
from llmforage.tuning.synthetic import DEFAULT_OPTIMUM, NoisyQuadratic

OPTIMUM = np.array(DEFAULT_OPTIMUM)
noisy_quadratic = NoisyQuadratic()


class Recorder:
    """Wraps an evaluator and keeps every call's genomes and seeds."""

    def __init__(self, inner=noisy_quadratic, fail_at: int | None = None) -> None:
        self.inner = inner
        self.fail_at = fail_at
        self.calls: list[tuple[np.ndarray, list[int]]] = []

    def __call__(self, genomes, seeds):
        if self.fail_at is not None and len(self.calls) == self.fail_at:
            raise KeyboardInterrupt("simulated interruption")
        self.calls.append((np.array(genomes), list(seeds)))
        return self.inner(genomes, seeds)


def small(**overrides) -> GASettings:
    return GASettings(
        **{"population": 8, "generations": 6, "trials": 3, "duration": 60.0, "seed": 7, **overrides}
    )


def numbers(result) -> dict:
    """Every number of a result except the wall time (which no two runs share)."""
    data = dataclasses.asdict(result)
    data.pop("wall_time_s")
    return data


# --- settings -----------------------------------------------------------------------------------------


def test_paper_preset():
    paper = GASettings.paper()
    assert (paper.population, paper.generations, paper.trials, paper.duration) == (10, 30, 10, 720.0)
    assert (paper.tournament_size, paper.swap_prob, paper.mutation_sigma, paper.elites) == (2, 0.5, 0.02, 1)
    assert paper.evaluations == 3000
    assert GASettings.paper(seed=3).seed == 3


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"population": 1}, "population"),
        ({"generations": 0}, "generations"),
        ({"trials": 0}, "trials"),
        ({"duration": 0.0}, "duration"),
        ({"duration": -5.0}, "duration"),
        ({"seed": -1}, "seed"),
        ({"crossover_prob": 1.5}, "crossover_prob"),
        ({"swap_prob": -0.1}, "swap_prob"),
        ({"mutation_sigma": 2.0}, "mutation_sigma"),
        ({"mutation_prob": 1.1}, "mutation_prob"),
        ({"tournament_size": 0}, "tournament_size"),
        ({"elites": -1}, "elites"),
        ({"populaton": 10}, "populaton"),
    ],
)
def test_bad_settings_name_the_field(kwargs, field):
    with pytest.raises(ValidationError) as info:
        GASettings(**kwargs)
    assert field in str(info.value)


@pytest.mark.parametrize(
    ("kwargs", "word"), [({"elites": 10}, "elites"), ({"tournament_size": 11}, "tournament")]
)
def test_settings_that_do_not_fit_the_population(kwargs, word):
    with pytest.raises(ValidationError, match=word):
        GASettings(population=10, **kwargs)


def test_settings_are_frozen():
    with pytest.raises(ValidationError):
        GASettings().population = 3


# --- determinism, seeds -------------------------------------------------------------------------------


def test_same_seed_same_run():
    first, second = run_ga(small(), noisy_quadratic), run_ga(small(), noisy_quadratic)
    assert numbers(first) == numbers(second)
    assert first.complete and first.generations_done == 6
    assert first.evaluations == 8 * 3 * 6


def test_other_seed_other_run():
    assert numbers(run_ga(small(seed=1), noisy_quadratic)) != numbers(run_ga(small(seed=2), noisy_quadratic))


def test_unseeded_run_records_its_seed_and_replays():
    unseeded = run_ga(small(seed=None), noisy_quadratic)
    assert isinstance(unseeded.seed, int) and 0 <= unseeded.seed < 2**63
    replay = run_ga(small(seed=unseeded.seed), noisy_quadratic)
    assert numbers(replay) == numbers(unseeded)


def test_generation_seeds_shared_within_and_fresh_between_generations():
    recorder = Recorder()
    result = run_ga(small(), recorder)
    # one evaluator call per generation, holding the whole population: every genome gets the same seeds
    assert len(recorder.calls) == 6
    assert all(genomes.shape == (8, len(PARAM_NAMES)) for genomes, _ in recorder.calls)
    seeds = [s for _, s in recorder.calls]
    assert seeds == result.seeds_by_generation
    assert seeds == [generation_seeds(7, g, 3) for g in range(6)]
    flat = [s for gen in seeds for s in gen]
    assert len(set(flat)) == len(flat)
    assert all(0 <= s < 2**63 for s in flat)


def test_executor_evaluator_chunks_share_the_seeds_and_match_serial():
    seen: list[tuple[int, list[int]]] = []

    def chunk(genomes, seeds):
        seen.append((len(genomes), list(seeds)))
        return noisy_quadratic(genomes, seeds)

    serial = run_ga(small(), noisy_quadratic)
    with ThreadPoolExecutor(max_workers=3) as pool:
        parallel = run_ga(small(), ExecutorEvaluator(pool, chunk, chunk_size=3))
    assert numbers(parallel) == numbers(serial)
    # 8 genomes in chunks of 3 -> 3 chunks per generation, all with that generation's seeds
    assert len(seen) == 3 * 6
    assert sorted(n for n, _ in seen[:3]) == [2, 3, 3]
    for g in range(6):
        assert {tuple(s) for _, s in seen[3 * g : 3 * g + 3]} == {tuple(serial.seeds_by_generation[g])}


def test_executor_evaluator_rejects_a_bad_chunk():
    with ThreadPoolExecutor(max_workers=2) as pool:
        evaluate = ExecutorEvaluator(pool, lambda genomes, seeds: np.zeros((1, len(seeds))), chunk_size=2)
        with pytest.raises(ValueError, match="shape"):
            evaluate(np.zeros((4, 7)), [1, 2])


@pytest.mark.parametrize("bad", [np.zeros((8, 2)), np.zeros(8), np.full((8, 3), np.nan)])
def test_evaluator_output_is_checked(bad):
    with pytest.raises(ValueError, match=r"shape|non-finite"):
        run_ga(small(), lambda genomes, seeds: bad)


def test_evaluator_cannot_corrupt_the_population():
    def vandal(genomes, seeds):
        scores = noisy_quadratic(genomes, seeds)
        genomes[:] = 1e9
        return scores

    assert numbers(run_ga(small(), vandal)) == numbers(run_ga(small(), noisy_quadratic))


# --- the GA works -------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ga_improves_a_synthetic_fitness(seed):
    settings = GASettings(population=12, generations=25, trials=2, duration=1.0, seed=seed, mutation_prob=0.3)
    result = run_ga(settings, noisy_quadratic)
    assert result.mean_fitness_by_generation[-1] > result.mean_fitness_by_generation[0] + 10.0
    assert result.best_fitness_by_generation[-1] > 90.0
    start = ((np.array(result.best_genome_by_generation[0]) - OPTIMUM) / UPPER) ** 2
    end = ((result.best_params.as_array() - OPTIMUM) / UPPER) ** 2
    assert end.sum() < start.sum()


def test_best_params_is_the_best_of_the_last_generation():
    # the last generation as the evaluator saw it: its genomes and the deposits it returned for them
    seen = []

    def evaluator(genomes, seeds):
        # the first generation scores far above the rest, so the best ever seen is not the answer
        deposits = noisy_quadratic(genomes, seeds) + (1000.0 if not seen else 0.0)
        seen.append((np.array(genomes), deposits.copy()))
        return deposits

    result = run_ga(small(), evaluator)
    assert len(seen) == small().generations
    genomes, deposits = seen[-1]
    fitness = deposits.mean(axis=1)
    best = int(np.argmax(fitness))
    assert isinstance(result.best_params, CPFAParams)
    np.testing.assert_allclose(result.best_params.as_array(), genomes[best])
    assert result.best_fitness == pytest.approx(fitness[best])
    assert result.mean_fitness_by_generation[-1] == pytest.approx(fitness.mean())
    assert max(result.best_fitness_by_generation) > result.best_fitness + 500


def test_elite_is_carried_and_re_evaluated():
    recorder = Recorder()
    result = run_ga(small(elites=1), recorder)
    for g in range(1, 6):
        # the elite sits first in the next generation and is scored again on the new seeds
        np.testing.assert_array_equal(recorder.calls[g][0][0], result.best_genome_by_generation[g - 1])
    assert result.best_params.as_array().tolist() == result.best_genome_by_generation[-1]


def test_no_elites_is_allowed():
    result = run_ga(small(elites=0, tournament_size=3), noisy_quadratic)
    assert result.complete


def test_initial_draws_follow_the_spec():
    rng = np.random.default_rng(0)
    X = CPFAInitialSampling().do(CPFAProblem(), 40_000, random_state=rng).get("X")
    means = dict(zip(PARAM_NAMES, X.mean(axis=0), strict=True))
    assert means["p_s"] == pytest.approx(0.5, abs=0.01)
    assert means["p_r"] == pytest.approx(0.5, abs=0.01)
    assert means["rho_u"] == pytest.approx(2 * math.pi, abs=0.1)
    assert means["lambda_i"] == pytest.approx(0.2, abs=0.01)  # Exp(rate 5)
    assert means["lambda_sf"] == pytest.approx(10.0, abs=0.15)
    assert means["lambda_lp"] == pytest.approx(10.0, abs=0.15)
    assert means["lambda_d"] == pytest.approx(0.1, abs=0.005)  # Exp(rate 10)
    # exponential, not uniform: the median of Exp(rate) is ln 2 / rate
    assert np.median(X[:, 3]) == pytest.approx(math.log(2) / 5, abs=0.01)
    assert np.all(X >= LOWER) and np.all(X <= UPPER)


def test_first_generation_the_evaluator_sees_is_the_initial_draw():
    recorder = Recorder()
    run_ga(GASettings(population=5000, generations=1, trials=1, seed=3), recorder)
    first = recorder.calls[0][0]
    assert first[:, PARAM_NAMES.index("lambda_i")].mean() == pytest.approx(0.2, abs=0.02)
    assert first[:, PARAM_NAMES.index("lambda_d")].mean() == pytest.approx(0.1, abs=0.01)


def test_reflection_at_the_bounds():
    lower, upper = np.array([0.0, 0.0]), np.array([1.0, 20.0])
    X = np.array([[-0.1, 20.5], [1.3, -3.0], [2.5, 41.0], [0.4, 7.0]])
    np.testing.assert_allclose(
        reflect_into(X, lower, upper), [[0.1, 19.5], [0.7, 3.0], [0.5, 1.0], [0.4, 7.0]]
    )


def test_mutation_step_is_two_percent_of_the_upper_bound():
    problem = CPFAProblem()
    mutation = ReflectedGaussianMutation(sigma=0.02, prob_var=1.0)
    middle = np.tile((LOWER + UPPER) / 2, (20_000, 1))
    stepped = mutation._do(problem, middle, random_state=np.random.default_rng(1))
    np.testing.assert_allclose((stepped - middle).std(axis=0), 0.02 * UPPER, rtol=0.03)


# --- bounds (property) --------------------------------------------------------------------------------


@hyp_settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    population=st.integers(2, 12),
    generations=st.integers(1, 4),
    trials=st.integers(1, 3),
    seed=st.integers(0, 2**63 - 1),
    sigma=st.floats(0.0, 1.0),
    mutation_prob=st.floats(0.0, 1.0),
    swap_prob=st.floats(0.0, 1.0),
    crossover_prob=st.floats(0.0, 1.0),
    data=st.data(),
)
def test_every_genome_the_evaluator_sees_is_within_bounds(
    population, generations, trials, seed, sigma, mutation_prob, swap_prob, crossover_prob, data
):
    elites = data.draw(st.integers(0, population - 1))
    tournament = data.draw(st.integers(1, population))
    settings = GASettings(
        population=population,
        generations=generations,
        trials=trials,
        seed=seed,
        mutation_sigma=sigma,
        mutation_prob=mutation_prob,
        swap_prob=swap_prob,
        crossover_prob=crossover_prob,
        elites=elites,
        tournament_size=tournament,
    )
    recorder = Recorder()
    result = run_ga(settings, recorder)
    assert len(recorder.calls) == generations
    for genomes, seeds in recorder.calls:
        assert genomes.shape == (population, 7) and len(seeds) == trials
        for j, name in enumerate(PARAM_NAMES):
            low, high = PARAM_BOUNDS[name]
            assert np.all(genomes[:, j] >= low) and np.all(genomes[:, j] <= high), name
    assert result.best_params.as_array().tolist() == result.best_genome_by_generation[-1]


# --- checkpoint and resume ----------------------------------------------------------------------------


@pytest.mark.parametrize("stop", [0, 1, 3, 5])
def test_resume_after_stop_equals_uninterrupted(tmp_path, stop):
    whole = run_ga(small(), noisy_quadratic)
    checkpoint = tmp_path / "ga.ckpt"
    partial = run_ga(small(), noisy_quadratic, checkpoint=checkpoint, stop_after=stop)
    assert partial.generations_done == stop and not partial.complete
    resumed = run_ga(small(), noisy_quadratic, checkpoint=checkpoint, resume=True)
    assert numbers(resumed) == numbers(whole)


def test_resume_after_a_crash_in_the_evaluator(tmp_path):
    whole = Recorder()
    expected = run_ga(small(), whole)
    checkpoint = tmp_path / "ga.ckpt"
    with pytest.raises(KeyboardInterrupt):
        run_ga(small(), Recorder(fail_at=4), checkpoint=checkpoint)
    rest = Recorder()
    resumed = run_ga(small(), rest, checkpoint=checkpoint, resume=True)
    assert numbers(resumed) == numbers(expected)
    # the resumed run evaluated exactly generations 5 and 6, with the genomes the whole run saw
    assert len(rest.calls) == 2
    for (got, got_seeds), (want, want_seeds) in zip(rest.calls, whole.calls[4:], strict=True):
        np.testing.assert_array_equal(got, want)
        assert got_seeds == want_seeds


def test_resume_twice_and_unseeded_resume(tmp_path):
    checkpoint = tmp_path / "ga.ckpt"
    first = run_ga(small(seed=None), noisy_quadratic, checkpoint=checkpoint, stop_after=2)
    # an unseeded resume takes the checkpoint's seed
    run_ga(small(seed=None), noisy_quadratic, checkpoint=checkpoint, resume=True, stop_after=4)
    resumed = run_ga(small(seed=None), noisy_quadratic, checkpoint=checkpoint, resume=True)
    assert numbers(resumed) == numbers(run_ga(small(seed=first.seed), noisy_quadratic))


def test_resuming_a_finished_run_evaluates_nothing(tmp_path):
    checkpoint = tmp_path / "ga.ckpt"
    done = run_ga(small(), noisy_quadratic, checkpoint=checkpoint)
    again = Recorder()
    assert numbers(run_ga(small(), again, checkpoint=checkpoint, resume=True)) == numbers(done)
    assert again.calls == []


def test_resume_with_other_settings_is_refused(tmp_path):
    checkpoint = tmp_path / "ga.ckpt"
    run_ga(small(), noisy_quadratic, checkpoint=checkpoint, stop_after=2)
    with pytest.raises(CheckpointError, match=r"population: checkpoint 8, requested 9"):
        run_ga(small(population=9), noisy_quadratic, checkpoint=checkpoint, resume=True)
    with pytest.raises(CheckpointError, match="seed"):
        run_ga(small(seed=8), noisy_quadratic, checkpoint=checkpoint, resume=True)


def test_existing_checkpoint_without_resume_is_refused(tmp_path):
    checkpoint = tmp_path / "ga.ckpt"
    run_ga(small(), noisy_quadratic, checkpoint=checkpoint, stop_after=1)
    with pytest.raises(CheckpointError, match="resume=True"):
        run_ga(small(), noisy_quadratic, checkpoint=checkpoint)


def test_resume_from_nothing_starts_fresh_and_garbage_is_refused(tmp_path):
    fresh = run_ga(small(), noisy_quadratic, checkpoint=tmp_path / "new.ckpt", resume=True)
    assert numbers(fresh) == numbers(run_ga(small(), noisy_quadratic))
    garbage = tmp_path / "garbage.ckpt"
    garbage.write_bytes(b"not a pickle")
    with pytest.raises(CheckpointError, match="checkpoint"):
        run_ga(small(), noisy_quadratic, checkpoint=garbage, resume=True)
    with pytest.raises(ValueError, match="checkpoint path"):
        run_ga(small(), noisy_quadratic, resume=True)


def test_progress_callback_sees_every_generation():
    reports = []
    result = run_ga(small(), noisy_quadratic, progress=reports.append)
    assert [r.generation for r in reports] == list(range(1, 7))
    assert [r.best_fitness for r in reports] == result.best_fitness_by_generation
    assert reports[-1].evaluations == result.evaluations


def test_executor_evaluator_on_a_process_pool_matches_serial():
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=2) as pool:
        parallel = run_ga(small(generations=3), ExecutorEvaluator(pool, noisy_quadratic, chunk_size=4))
    assert numbers(parallel) == numbers(run_ga(small(generations=3), noisy_quadratic))
