"""The GA's cost model (paper Sec. 5.1, eq. 1): T = t_eval x N_trials x P x G.

Gazebo runs in real time, so t_eval is the trial's simulated duration in seconds of wall-clock time; the
paper's run, 12 min x 10 trials x 10 genomes x 30 generations, is 600 h, and re-tuning each of the 36
configurations would be 36 x 600 = 21,600 h (paper Sec. 6).  ``real_time_factor`` > 1 models a simulator
running faster than real time.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from llmforage.tuning.settings import GASettings


def gazebo_hours(
    trial_duration_s: float,
    trials: int,
    population: int,
    generations: int,
    cells: int = 1,
    real_time_factor: float = 1.0,
) -> float:
    """Eq. 1 in hours: ``cells`` configurations tuned one after another in a real-time simulator."""
    if real_time_factor <= 0:
        raise ValueError(f"real_time_factor = {real_time_factor} must be > 0")
    for name, value in (("trials", trials), ("population", population), ("generations", generations)):
        if value < 0:
            raise ValueError(f"{name} = {value} must be >= 0")
    return trial_duration_s * trials * population * generations * cells / real_time_factor / 3600.0


def settings_gazebo_hours(settings: GASettings, cells: int = 1) -> float:
    """Eq. 1 for a GA run with ``settings``."""
    return gazebo_hours(settings.duration, settings.trials, settings.population, settings.generations, cells)


#: The paper's figure: 720 s x 10 x 10 x 30 = 600 h.
PAPER_GAZEBO_HOURS = settings_gazebo_hours(GASettings.paper())


@dataclass(frozen=True)
class CostComparison:
    gazebo_hours: float
    wall_time_s: float
    speedup: float  # Gazebo wall time / our wall time; inf for a zero measured time
    evaluations: int

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)

    def format(self) -> str:
        return (
            f"{self.evaluations} trials: {self.gazebo_hours:,.1f} h in real-time Gazebo (eq. 1) vs "
            f"{format_duration(self.wall_time_s)} measured here: {self.speedup:,.0f}x faster"
        )


def cost_comparison(settings: GASettings, wall_time_s: float, cells: int = 1) -> CostComparison:
    """Eq. 1 for ``settings`` against a measured wall time (of all ``cells`` together)."""
    if wall_time_s < 0:
        raise ValueError(f"wall_time_s = {wall_time_s} must be >= 0")
    hours = settings_gazebo_hours(settings, cells)
    speedup = hours * 3600.0 / wall_time_s if wall_time_s > 0 else float("inf")
    return CostComparison(hours, wall_time_s, speedup, settings.evaluations * cells)


def format_cost_comparison(settings: GASettings, wall_time_s: float, cells: int = 1) -> str:
    return cost_comparison(settings, wall_time_s, cells).format()


def format_duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.1f} s"
    if seconds < 7200:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.2f} h"
