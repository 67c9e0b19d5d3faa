"""pymoo operators for the CPFA GA (docs/cpfa.md, "Parameters" and "GA"; paper Sec. 5.1, Table 1).

- :class:`CPFAInitialSampling`: the initial draws of docs/cpfa.md (uniform, or exponential clipped to the
  bounds).
- :class:`GeneSwapCrossover`: pymoo's uniform crossover with the per-gene swap probability exposed.
- :class:`ReflectedGaussianMutation`: per-gene Gaussian steps, sigma a fraction of each gene's upper bound,
  reflected back inside the bounds (pymoo's ``GM`` re-draws out-of-bound genes instead, which piles
  probability away from the bounds that ``p_r`` ~ 0.001 sits right next to).
- :class:`ElitistGA`: pymoo's ``GA`` made generational with elites re-evaluated on every generation's seeds.

Every operator draws from the ``random_state`` pymoo passes in (the algorithm's own ``Generator``), so a
pickled algorithm carries the whole random state and a resumed run repeats an uninterrupted one exactly.
"""

from __future__ import annotations

import numpy as np
from pymoo.algorithms.soo.nonconvex.ga import GA, FitnessSurvival
from pymoo.core.mutation import Mutation
from pymoo.core.population import Population
from pymoo.core.problem import Problem
from pymoo.core.sampling import Sampling
from pymoo.operators.crossover.ux import UniformCrossover
from pymoo.operators.selection.tournament import TournamentSelection
from pymoo.util.misc import crossover_mask

from llmforage.config.models import PARAM_BOUNDS, PARAM_NAMES

LOWER = np.array([PARAM_BOUNDS[n][0] for n in PARAM_NAMES], dtype=np.float64)
UPPER = np.array([PARAM_BOUNDS[n][1] for n in PARAM_NAMES], dtype=np.float64)

#: Initial draw per gene (docs/cpfa.md, "Parameters"): ("uniform", None) over the bounds, or
#: ("exponential", rate).
INITIAL_DRAWS: dict[str, tuple[str, float | None]] = {
    "p_s": ("uniform", None),
    "p_r": ("uniform", None),
    "rho_u": ("uniform", None),
    "lambda_i": ("exponential", 5.0),
    "lambda_sf": ("uniform", None),
    "lambda_lp": ("uniform", None),
    "lambda_d": ("exponential", 10.0),
}


class CPFAProblem(Problem):
    """The 7-gene box the GA searches; never evaluated by pymoo itself (the evaluation is injected)."""

    def __init__(self) -> None:
        super().__init__(n_var=len(PARAM_NAMES), n_obj=1, xl=LOWER.copy(), xu=UPPER.copy())


class CPFAInitialSampling(Sampling):
    """The initial draws of docs/cpfa.md, "Parameters"; ``first`` genomes (a warm start) replace the first
    rows after drawing, so the random stream, and so the other genomes, are the same with or without them."""

    def __init__(self, first: np.ndarray | None = None) -> None:
        super().__init__()
        self.first = None if first is None else np.atleast_2d(np.asarray(first, dtype=np.float64))

    def _do(self, problem, n_samples, *args, random_state=None, **kwargs):
        X = np.empty((n_samples, len(PARAM_NAMES)), dtype=np.float64)
        for j, name in enumerate(PARAM_NAMES):
            kind, rate = INITIAL_DRAWS[name]
            if kind == "uniform":
                X[:, j] = random_state.uniform(LOWER[j], UPPER[j], size=n_samples)
            else:
                X[:, j] = random_state.exponential(1.0 / rate, size=n_samples)
        if self.first is not None:
            k = min(len(self.first), n_samples)
            X[:k] = self.first[:k]
        return np.clip(X, LOWER, UPPER)


class GeneSwapCrossover(UniformCrossover):
    """Uniform crossover, two parents -> two children, each gene swapped with ``swap_prob``."""

    def __init__(self, swap_prob: float = 0.5, **kwargs) -> None:
        super().__init__(**kwargs)
        self.swap_prob = float(swap_prob)

    def _do(self, _, X, random_state=None, **kwargs):
        _, n_matings, n_var = X.shape
        swap = random_state.random((n_matings, n_var)) < self.swap_prob
        return crossover_mask(X, swap)


def reflect_into(X: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Fold values back into [lower, upper] as a mirror would, however far they overshoot."""
    width = upper - lower
    # a triangle wave of period 2*width: repeated reflection in closed form
    folded = np.mod(X - lower, 2.0 * width)
    folded = np.where(folded > width, 2.0 * width - folded, folded)
    # the clip only absorbs floating-point round-off at the bounds
    return np.clip(lower + folded, lower, upper)


class ReflectedGaussianMutation(Mutation):
    """Each gene with probability ``prob_var``: x += N(0, sigma * upper bound), reflected at the bounds."""

    def __init__(self, sigma: float = 0.02, prob_var: float = 0.1, **kwargs) -> None:
        # prob=1: every offspring is a mutation candidate; the per-gene probability does the thinning
        super().__init__(prob=1.0, prob_var=prob_var, **kwargs)
        self.sigma = float(sigma)

    def _do(self, problem, X, *args, random_state=None, **kwargs):
        X = np.asarray(X, dtype=np.float64)
        prob_var = self.get_prob_var(problem, size=len(X))
        mutate = random_state.random(X.shape) < np.reshape(prob_var, (-1, 1))
        step = random_state.normal(0.0, 1.0, size=X.shape) * (self.sigma * problem.xu)
        return reflect_into(np.where(mutate, X + step, X), problem.xl, problem.xu)


def tournament_winner(pop, P, random_state=None, **kwargs):
    """Per row of candidate indices ``P`` (n, k): the one of lowest F (highest fitness), ties at random.

    pymoo's ``comp_by_cv_and_fitness`` looks at two candidates only, so it cannot run a k-tournament, and
    its decorator makes it unpicklable, which would break the checkpoint.  There are no constraints here.
    """
    objective = pop.get("F")[:, 0][P]
    best = objective == objective.min(axis=1, keepdims=True)
    # a random key among the tied candidates breaks ties without favouring the first index
    keys = np.where(best, random_state.random(P.shape), -1.0)
    return P[np.arange(len(P)), np.argmax(keys, axis=1)][:, None]


class ElitistGA(GA):
    """A generational GA: generation g+1 = the ``elites`` best of g (re-evaluated) + offspring of g.

    pymoo's default survival merges parents and offspring (mu + lambda) and keeps their old fitness; with a
    noisy fitness that keeps lucky genomes forever.  Here every genome of a generation, elites included, is
    scored on that generation's fresh seeds, so the whole generation is one P x T evaluator call.
    """

    def __init__(
        self,
        pop_size: int,
        elites: int,
        tournament_size: int,
        crossover_prob: float,
        swap_prob: float,
        mutation_sigma: float,
        mutation_prob: float,
        first_genomes: np.ndarray | None = None,
    ) -> None:
        super().__init__(
            pop_size=pop_size,
            sampling=CPFAInitialSampling(first_genomes),
            selection=TournamentSelection(func_comp=tournament_winner, pressure=tournament_size),
            crossover=GeneSwapCrossover(swap_prob=swap_prob, prob=crossover_prob),
            mutation=ReflectedGaussianMutation(sigma=mutation_sigma, prob_var=mutation_prob),
            survival=FitnessSurvival(),
            # a duplicate of a parent is a legitimate child (no crossover, no mutation), as in the reference
            eliminate_duplicates=False,
            n_offsprings=pop_size - elites,
            output=None,
            # sort the initial generation too, so the elites of generation 2 are its best genomes
            advance_after_initial_infill=True,
        )
        self.elites = elites

    def _infill(self):
        offspring = super()._infill()
        if offspring is None:
            return None
        if self.elites == 0:
            return offspring
        # self.pop is sorted best first by FitnessSurvival; fresh individuals so they are evaluated again
        elite = Population.new("X", self.pop.get("X")[: self.elites].copy())
        return Population.merge(elite, offspring)

    def _advance(self, infills=None, **kwargs):
        # generational replacement: the survivors are exactly this generation (elites already inside)
        self.pop = self.survival.do(
            self.problem, infills, n_survive=self.pop_size, algorithm=self, random_state=self.random_state
        )
