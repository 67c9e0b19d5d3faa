"""GA settings (paper Sec. 5.1; docs/cpfa.md, "GA"): one frozen model, validated, with the paper's preset.

Operator defaults follow the reference evolver (Qi Lu's ga.py / CPFA-ARGoS iAntGA): binary tournament,
uniform crossover swapping each gene with p = 0.5, per-gene Gaussian mutation with sigma = 2% of the gene's
upper bound reflected at the bounds, one elite.  The reference mutates each gene with probability
``mut_rate`` (0.1 in its constructor); we use that as ``mutation_prob``.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, model_validator


class GASettings(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=True)

    population: int = Field(10, ge=2, le=100_000, description="genomes per generation")
    generations: int = Field(30, ge=1, le=100_000, description="generations, the initial one included")
    trials: int = Field(10, ge=1, le=100_000, description="trials per genome per generation")
    duration: float = Field(720.0, gt=0.0, le=1e7, description="simulated seconds per trial")
    seed: int | None = Field(
        None, ge=0, le=2**63 - 1, description="GA seed; None draws one and records it in the result"
    )
    tournament_size: int = Field(2, ge=1, le=100_000, description="genomes per selection tournament")
    crossover_prob: float = Field(1.0, ge=0.0, le=1.0, description="P(a mating applies crossover)")
    swap_prob: float = Field(0.5, ge=0.0, le=1.0, description="P(uniform crossover swaps a gene)")
    mutation_sigma: float = Field(
        0.02, ge=0.0, le=1.0, description="Gaussian mutation std-dev as a fraction of the gene's upper bound"
    )
    mutation_prob: float = Field(0.1, ge=0.0, le=1.0, description="P(a gene of an offspring is mutated)")
    elites: int = Field(
        1, ge=0, le=100_000, description="best genomes copied unchanged into the next generation"
    )
    warm_start: bool = Field(
        False,
        description="put the CPFAExample reference set into the initial population (the others drawn as "
        "docs/cpfa.md says); off in the paper's GA",
    )

    @model_validator(mode="after")
    def _fits_population(self) -> GASettings:
        if self.elites >= self.population:
            raise ValueError(
                f"elites = {self.elites} must be smaller than population = {self.population} "
                "(otherwise no offspring is ever made)"
            )
        if self.tournament_size > self.population:
            raise ValueError(
                f"tournament_size = {self.tournament_size} must not exceed population = {self.population}"
            )
        return self

    @classmethod
    def paper(cls, **overrides: object) -> GASettings:
        """Paper Sec. 5.1: population 10, 30 generations, 10 trials per genome, 12-minute trials."""
        return cls(**{"population": 10, "generations": 30, "trials": 10, "duration": 720.0, **overrides})

    @property
    def evaluations(self) -> int:
        """Trials a complete run simulates: population x trials x generations."""
        return self.population * self.trials * self.generations
