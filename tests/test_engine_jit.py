"""The engine's numba cache is keyed by the source of every kernel module (engine.jit), and the kernels'
integer codes are the enums of engine.codes (engine.state).

numba's own ``cache=True`` notices only edits to the file that defines a function; a kernel that inlines a
helper from another file would keep running stale machine code.  These tests pin the property that makes
that impossible: the cache directory's name changes with any kernel source, and every module a kernel
module depends on is part of the key.
"""

from __future__ import annotations

import ast
import shutil
from pathlib import Path

import pytest

from llmforage.engine import jit, state
from llmforage.engine.codes import Action, Event, LogKind, RobotState, TripType
from llmforage.engine.trajectory import LOG_KINDS

ENGINE = Path(jit.__file__).parent


def _engine_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            if node.module.startswith("llmforage.engine."):
                names.add(node.module.rsplit(".", 1)[1] + ".py")
            elif node.module == "llmforage.engine":
                names.update(f"{alias.name}.py" for alias in node.names)
    return names


def test_every_kernel_module_and_what_it_imports_is_in_the_key():
    kernel_files = {
        p.name for p in ENGINE.glob("*.py") if "from llmforage.engine.jit import" in p.read_text()
    }
    assert kernel_files, "no kernel modules found"
    assert kernel_files <= set(jit.KERNEL_MODULES)
    for name in jit.KERNEL_MODULES:
        deps = _engine_imports(ENGINE / name) - {"jit.py"}
        missing = deps - set(jit.KERNEL_MODULES)
        assert not missing, f"{name} imports {missing}, which the cache key does not cover"


@pytest.mark.parametrize("module", jit.KERNEL_MODULES)
def test_editing_any_kernel_module_changes_the_cache_directory(tmp_path, module):
    for name in jit.KERNEL_MODULES:
        shutil.copy(ENGINE / name, tmp_path / name)
    before = jit.kernel_source_hash(tmp_path)
    assert before == jit.kernel_source_hash(tmp_path)
    with (tmp_path / module).open("a") as fh:
        fh.write("\n# an edit\n")
    assert jit.kernel_source_hash(tmp_path) != before


def test_compiled_kernels_are_cached_under_the_keyed_directory():
    from llmforage.config import SimConfig, TrialConfig
    from llmforage.engine.sim import Simulation
    from llmforage.policies.cpfa import CPFAPolicy

    Simulation(SimConfig(trial=TrialConfig(robots=2, duration=2.0)), [0]).run(CPFAPolicy())
    cache = jit.kernel_cache_dir()
    assert cache.name == jit.kernel_source_hash()
    cached = {p.name.split(".")[0] for p in cache.rglob("*.nbi")}
    assert {"driver", "controller_reference", "controller_continuous"} <= cached


def test_kernel_codes_are_the_enums():
    assert tuple(int(s) for s in RobotState) == (
        state.DEPARTING,
        state.SEARCHING,
        state.RETURNING,
        state.WAITING,
        state.SURVEYING,
    )
    assert len(RobotState) == state.N_STATES and len(TripType) == state.N_TRIPS
    assert tuple(int(e) for e in Event) == (state.EV_POST_DEPOSIT, state.EV_ARRIVAL, state.EV_STARVATION)
    actions = (state.A_SITE, state.A_PHER, state.A_UNINFORMED, state.A_CONTINUE, state.A_RETURN)
    assert actions == tuple(int(a) for a in Action)
    assert tuple(k.name.lower() for k in LogKind) == LOG_KINDS
    assert LOG_KINDS.index("pickup") == state.LOG_PICKUP and LOG_KINDS.index("search") == state.LOG_SEARCH
