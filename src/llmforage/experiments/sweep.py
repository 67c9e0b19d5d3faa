"""A sweep: every cell of an experiment's grid under every policy, on the same seed list, into one results
store, resumable: the paper's experiment in one command (docs/llm-foraging.md, "Experiment protocol").

    loaded = load_experiment("paper")
    summary = run_sweep(loaded, "runs/paper.sqlite", make_executor("process"))

The coordinator plans the tasks (a batch of trials of one cell and policy), skips every trial the store
already holds, hands the rest to the executor and writes each finished task in one transaction.  Killed at
any moment and run again, it ends with exactly the trials of an uninterrupted run: nothing lost, nothing
duplicated, the same numbers.  A store made by another experiment file or engine is refused unless a new
store is asked for (the old one is kept beside it, and its cached LLM answers are carried over).

Before the store is opened, every LLM policy with a remote backend is asked one real decision
(:func:`preflight_endpoints`): a dead, wrong or non-LLM endpoint stops the sweep with
:class:`~llmforage.llm.base.EndpointError` before any trial, and the openai-compatible backend's
structured-output mode is negotiated once, there, for all its tasks.  A task whose circuit breaker opens
(the endpoint stopped answering mid-sweep) is recorded as failed and stops the sweep with
:class:`~llmforage.llm.base.CircuitOpenError`; any other failed task is recorded and the sweep goes on.
"""

from __future__ import annotations

import re
import shutil
import sqlite3
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from llmforage import __version__
from llmforage.config import (
    ConfigError,
    CPFAParams,
    ResourceConfig,
    SimConfig,
    load_params,
    validate,
)
from llmforage.config.experiment import LoadedExperiment
from llmforage.config.named_params import resolve_params, resolve_params_dir
from llmforage.engine.jit import kernel_source_hash
from llmforage.experiments.executors import Executor
from llmforage.experiments.runner import terminate_on_sigterm
from llmforage.experiments.store import ResultsStore
from llmforage.experiments.tasks import Task

Progress = Callable[[int, int, int], None]  # (trials done, trials in the sweep, trials failed)


@dataclass(frozen=True)
class Cell:
    index: int
    config: SimConfig  # without a policy's parameters

    @property
    def label(self) -> str:
        return self.config.label()


@dataclass
class SweepSummary:
    store: str
    new_store: bool
    tasks: int
    tasks_skipped: int
    tasks_failed: int
    trials: int
    trials_done_before: int
    trials_failed: int
    answers_imported: int
    wall_s: float
    preflight: dict[str, dict] | None = None  # by LLM policy: what its endpoint's preflight found


def experiment_cells(loaded: LoadedExperiment) -> list[Cell]:
    """Every cell's configuration; one that cannot be (nests outside a cell's arena, a tick the MPFA's
    avoidance cannot count in) is a ConfigError naming the file, the cell and the field."""
    spec = loaded.spec
    exp, grid = spec.experiment, spec.grid
    cells = []
    for index, (robots, arena, distribution) in enumerate(grid.cells()):
        resources = {"count": grid.resources_for(arena), "distribution": distribution}
        if grid.clusters != ResourceConfig.model_fields["clusters"].default:
            resources["clusters"] = grid.clusters
        trial = {"robots": robots, "duration": exp.duration, "tick": exp.tick}
        if exp.goal_fraction is not None:
            trial["goal_fraction"] = exp.goal_fraction
        data = {
            "robot": exp.robot, "controller": exp.controller, "arena": {"size": arena},
            "resources": resources, "trial": trial,
            "nests": spec.nests.model_dump(), "mechanics": spec.mechanics.model_dump(),
        }  # fmt: skip
        where = f"{loaded.source}: cell {index} ({robots} robots, {arena:g} m, {distribution})"
        cells.append(Cell(index, validate(SimConfig, data, where)))
    return cells


def policy_params(loaded: LoadedExperiment, spec, cell: Cell) -> CPFAParams:
    """The CPFA parameters a policy runs a cell with (LLM-Foraging shares its baseline's)."""
    if spec.kind == "cpfa-per-config":
        path = resolve_params_dir(spec.params_dir, loaded.folder) / f"{cell.label}.toml"
        if not path.is_file():
            raise ConfigError(
                f"policy {spec.name!r}: no tuned parameters for cell {cell.label} ({path}); "
                "make them with `llmforage tune --per-config`"
            )
        return load_params(path)
    return resolve_params(spec.params, loaded.folder)


def experiment_meta(loaded: LoadedExperiment) -> dict[str, str]:
    exp = loaded.spec.experiment
    return {
        "experiment": exp.name,
        "experiment_toml": loaded.text,
        "experiment_sha256": loaded.sha256,
        "package_version": __version__,
        "engine": kernel_source_hash(),
        "controller": exp.controller,
        "robot": exp.robot,
        "baseline": loaded.spec.baseline,
    }


def plan_check(loaded: LoadedExperiment) -> None:
    """Fail before any work on what a sweep would only find later: a parameter file that does not load,
    a cell that cannot be laid out, an LLM base URL that is no URL."""
    from llmforage.engine.sim import Simulation
    from llmforage.llm.preflight import check_base_url

    for spec in loaded.spec.policies:
        if spec.kind == "llm" and spec.base_url:
            check_base_url(spec.base_url, f"policy {spec.name!r}: base_url")
        if spec.kind == "replay":
            replay_log(loaded, spec)
        if spec.kind == "learned":
            learned_weights(loaded, spec)
    for cell in experiment_cells(loaded):
        for spec in loaded.spec.policies:
            policy_params(loaded, spec, cell)
        Simulation(cell.config, [loaded.spec.experiment.base_seed])


def replay_log(loaded: LoadedExperiment, spec) -> Path:
    """The decision log a replay policy plays back, checked to load (a ConfigError naming the policy)."""
    from llmforage.decisions.log import load_decision_log

    path = loaded.resolve(spec.log)
    try:
        records = load_decision_log(path)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ConfigError(f"policy {spec.name!r}: log {path}: {exc}") from None
    if not records:
        raise ConfigError(f"policy {spec.name!r}: log {path} holds no decision records")
    return path


def weights_file(loaded: LoadedExperiment, spec) -> str:
    """A learned policy's ``weights`` as its tasks get it: ``"shipped"`` or an absolute path."""
    return spec.weights if spec.weights == "shipped" else str(loaded.resolve(spec.weights).resolve())


def learned_weights(loaded: LoadedExperiment, spec) -> str:
    """The weights file a learned policy loads (``"shipped"``, or a path relative to the experiment file),
    checked to load and to fit this observation layout (a ConfigError naming the policy)."""
    from llmforage.policies.learned import WeightsError, load_weights

    weights = weights_file(loaded, spec)
    try:
        load_weights(weights)
    except WeightsError as exc:
        raise ConfigError(f"policy {spec.name!r}: {exc}") from None
    return weights


def task_spec(loaded: LoadedExperiment, spec, preflight: dict[str, dict] | None) -> dict:
    """A policy's spec as its tasks get it: plain data, its files' paths absolute, an openai-compatible
    backend with the structured-output mode the preflight negotiated."""
    policy_spec = spec.model_dump(mode="json")
    if spec.kind == "replay":
        policy_spec["log"] = str(loaded.resolve(spec.log).resolve())
    if spec.kind == "learned":
        policy_spec["weights"] = weights_file(loaded, spec)
        if policy_spec.get("whitelist") is None:
            policy_spec.pop("whitelist", None)
    negotiated = (preflight or {}).get(spec.name, {}).get("response_format")
    if spec.kind == "llm" and spec.backend == "openai-compatible" and negotiated:
        policy_spec["response_format"] = negotiated
    return policy_spec


def preflight_endpoints(loaded: LoadedExperiment) -> dict[str, dict]:
    """Ask every LLM policy with a remote backend one decision before any trial; its report by policy
    name (with the structured-output mode its tasks will use), or EndpointError naming the policy."""
    from llmforage.llm.base import EndpointError
    from llmforage.llm.registry import create_backend
    from llmforage.policies.llm import llm_backend_options

    reports: dict[str, dict] = {}
    for spec in loaded.spec.policies:
        if spec.kind != "llm" or spec.backend == "embedded":
            continue
        with create_backend(spec.backend, **llm_backend_options(spec.model_dump())) as backend:
            try:
                reports[spec.name] = backend.preflight(spec.timeout)
            except EndpointError as exc:
                raise EndpointError(f"policy {spec.name!r}: {exc}") from None
    return reports


def _task_file(task_id: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", task_id) + ".jsonl"


def plan(
    loaded: LoadedExperiment,
    store: ResultsStore,
    journal_dir: Path,
    preflight: dict[str, dict] | None = None,
) -> tuple[list[Task], int, int]:
    """The tasks still to run, and how many tasks and trials were already done; an LLM policy whose
    structured-output mode the preflight negotiated runs every task with that mode."""
    exp = loaded.spec.experiment
    seeds = loaded.spec.seeds
    batch = exp.batch or len(seeds)
    finished = store.finished()
    tasks: list[Task] = []
    skipped = done_before = 0
    for cell in experiment_cells(loaded):
        for spec in loaded.spec.policies:
            config = cell.config.model_copy(update={"params": policy_params(loaded, spec, cell)})
            for start in range(0, len(seeds), batch):
                chunk = tuple(seeds[start : start + batch])
                done = sum((cell.index, spec.name, s) in finished for s in chunk)
                done_before += done
                if done == len(chunk):
                    skipped += 1
                    continue
                task_id = f"{cell.index}:{spec.name}:{chunk[0]}"
                llm = spec.kind == "llm"
                policy_spec = task_spec(loaded, spec, preflight)
                tasks.append(
                    Task(
                        task=task_id,
                        cell=cell.index,
                        policy=spec.name,
                        policy_spec=policy_spec,
                        config_json=config.model_dump_json(),
                        seeds=chunk,
                        cached_answers=store.cached_answers(chunk) if llm else {},
                        journal=str(journal_dir / _task_file(task_id)) if llm else None,
                    )
                )
    return tasks, skipped, done_before


def _set_aside(path: Path) -> Path:
    """Move an old store (checkpointed, with its WAL folded in) out of the way; returns where it went."""
    db = sqlite3.connect(path)
    try:
        db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    finally:
        db.close()
    aside = path.with_name(f"{path.name}.old-{time.strftime('%Y%m%d-%H%M%S')}")
    shutil.move(path, aside)
    for suffix in ("-wal", "-shm"):
        side = path.with_name(path.name + suffix)
        if side.exists():
            side.unlink()
    return aside


def run_sweep(
    loaded: LoadedExperiment,
    store_path: str | Path,
    executor: Executor,
    *,
    new: bool = False,
    progress: Progress | None = None,
) -> SweepSummary:
    started = time.perf_counter()
    store_path = Path(store_path)
    preflight = preflight_endpoints(loaded)  # before the store: a dead endpoint leaves nothing behind
    old: Path | None = None
    if new and store_path.exists():
        old = _set_aside(store_path)
    cells = experiment_cells(loaded)
    with ResultsStore(store_path) as store:
        created = store.bind(
            experiment_meta(loaded),
            [
                {
                    "cell": c.index,
                    "label": c.label,
                    "robots": c.config.trial.robots,
                    "arena": c.config.arena.size,
                    "distribution": c.config.resources.distribution,
                    "resources": c.config.resources.count,
                    "config_json": c.config.model_dump_json(),
                }
                for c in cells
            ],
        )
        if old is not None:
            store.copy_cache_from(old)
        journal_dir = store_path.with_name(store_path.name + ".journal")
        imported = store.import_journals(journal_dir)
        journal_dir.mkdir(parents=True, exist_ok=True)
        tasks, skipped, done_before = plan(loaded, store, journal_dir, preflight)
        total = len(cells) * len(loaded.spec.policies) * len(loaded.spec.seeds)
        done, failed, tasks_failed = done_before, 0, 0
        if progress is not None:
            progress(done, total, failed)
        # SIGTERM stops the sweep as Ctrl-C does (runner.Terminated is a KeyboardInterrupt): the tasks
        # written so far stay in the store, its owner closes the executor, and a rerun resumes
        with terminate_on_sigterm():
            for result in executor.run(tasks):
                store.write_task(result)
                journal = journal_dir / _task_file(result.task)
                if journal.exists():
                    journal.unlink()
                if result.status == "ok":
                    done += len(result.seeds)
                else:
                    failed += len(result.seeds)
                    tasks_failed += 1
                if progress is not None:
                    progress(done, total, failed)
                if result.stop is not None:
                    from llmforage.llm.base import CircuitOpenError

                    raise CircuitOpenError(
                        f"task {result.task} ({result.policy}): {result.stop}. The sweep stopped; its "
                        f"finished tasks are in {store_path}: run it again once the endpoint answers"
                    )
        if journal_dir.is_dir() and not any(journal_dir.iterdir()):
            journal_dir.rmdir()
    return SweepSummary(
        store=str(store_path),
        new_store=created,
        tasks=len(tasks) + skipped,
        tasks_skipped=skipped,
        tasks_failed=tasks_failed,
        trials=total,
        trials_done_before=done_before,
        trials_failed=failed,
        answers_imported=imported,
        wall_s=time.perf_counter() - started,
        preflight=preflight,
    )
