"""Bad ``[nests]``, ``[nests.depot]`` and ``[mechanics]`` tables (docs/mpfa.md), through every command
that reads a configuration or an experiment file: ``run``, ``layout`` and ``tune`` (``--config``) and
``sweep`` (the same tables in the experiment file).  Each exits with code 2, says one line naming the field
and what is allowed, and writes nothing."""

from __future__ import annotations

import re

import pytest
from typer.testing import CliRunner

from cli_checks import assert_refused
from llmforage.cli import app
from llmforage.cli.config import ConfigOptions, build_config
from llmforage.config import ConfigError, SimConfig, load_sim_config
from llmforage.config.experiment import load_experiment
from llmforage.experiments.sweep import experiment_cells

runner = CliRunner()

EXPERIMENT = """
[experiment]
name = "nests"
trials = 1
duration = 5.0

[grid]
robots = [4]
arenas = [8.0]
distributions = ["random"]

[[policies]]
name = "GA-CPFA"
kind = "cpfa"
"""

QUADRANTS = '[nests]\ncount = 4\nlayout = "quadrants"\n'
DYNAMIC = QUADRANTS + "dynamic = true\n"
#: (the tables, what the one error line says), for the turtlebot3's 8 m arena at the default tick 0.1 s
BAD_TABLES = [
    ('[nests]\ncount = 2\nlayout = "custom"\npositions = [[0.0, 0.0], [5.0, 0.0]]\n',
     "nests.positions: nest 1 at (5, 0) is outside the forage range [-3.795, 3.795] m"),
    ('[nests]\ncount = 2\nlayout = "custom"\npositions = [[0.0, 0.0], [0.5, 0.0]]\n',
     "nests.positions: nests 0 and 1 overlap (centres 0.5 m apart; at least 2 x nest radius = 1 m)"),
    ("[nests]\ncount = 0\n",
     "nests.count: Input should be greater than or equal to 1 (got 0); allowed [1, 10000]"),
    ('[nests]\ncount = 3\nlayout = "quadrants"\n',
     "nests.count: layout 'quadrants' has exactly 4 nests (got 3); allowed 4"),
    ('[nests]\ncount = 4\nlayout = "centre"\n',
     "nests.count: layout 'centre' has exactly 1 nest (got 4); allowed 1"),
    ('[nests]\ncount = 3\nlayout = "grid"\n',
     "nests.count: layout 'grid' needs a square count (got 3); allowed 1, 4, 9, ..."),
    ('[nests]\ncount = 3\nlayout = "custom"\npositions = [[2.0, 2.0], [-2.0, -2.0]]\n',
     "nests.positions: layout 'custom' needs nests.count = 3 positions, got 2"),
    ('[nests]\ncount = 4\nlayout = "quadrants"\npositions = [[2.0, 2.0]]\n',
     "nests.positions: only for layout = 'custom'"),
    (DYNAMIC + "[nests.depot]\nspeed = 2.0\n",
     "nests.depot.speed: Input should be less than or equal to 1 (got 2.0); allowed (0, 1]"),
    (DYNAMIC + "[nests.depot]\nspeed = 0.0\n",
     "nests.depot.speed: Input should be greater than 0 (got 0.0); allowed (0, 1]"),
    (DYNAMIC + "[nests.depot]\ndrift_margin = 50.0\n",
     "nests.depot.drift_margin: 50 m leaves no room for depots inside the forage range [-3.795, 3.795] m"),
    (DYNAMIC + "[nests.depot]\nsped = 0.1\n", "nests.depot.sped: unknown key"),
    ("[mechanics]\nswitch_period = 0.75\n",
     "mechanics.switch_period: must be a whole number of 0.5 s checks (0.5, 1, 5, ...) (got 0.75); "
     "allowed [0.5, 3600]"),
    ("[mechanics]\ngive_up_period = 0.2\n", "mechanics.give_up_period: Input should be greater than or equal "
     "to 0.5 (got 0.2); allowed [0.5, 3600]"),
    ("[mechanics]\ncontrol_rate = 0.5\n",
     "mechanics.control_rate: Input should be greater than or equal to 1 (got 0.5); allowed [1, 1000]"),
    ('[mechanics]\navoidance = "mpfa"\n',
     "mechanics.avoidance: 'mpfa' counts its delay in control periods, so trial.tick (got 0.1 s) must be the "
     "control period; allowed trial.tick = 0.0625 s (the turtlebot3's controller runs at 16 Hz), or "
     "mechanics.control_rate = 10 Hz"),
    ('[mechanics]\navoidance = "mpfa"\ncontrol_rate = 32\n',
     "mechanics.avoidance: 'mpfa' counts its delay in control periods, so trial.tick (got 0.1 s) must be the "
     "control period; allowed trial.tick = 0.03125 s (mechanics.control_rate = 32 Hz), or "
     "mechanics.control_rate = 10 Hz"),
    ('[mechanics]\navoidance = "sideways"\n', "mechanics.avoidance: Input should be 'cpfa-argos' or 'mpfa'"),
]  # fmt: skip

COMMANDS = ("run", "layout", "tune", "sweep")


def command_line(command: str, tables: str, tmp_path) -> list[str]:
    """The command reading ``tables``, every output it would write under ``tmp_path / "out"``."""
    out = tmp_path / "out"
    if command == "sweep":
        (tmp_path / "exp.toml").write_text(EXPERIMENT + "\n" + tables)
        return ["sweep", "exp.toml", "--store", str(out / "s.sqlite"), "--executor", "inline"]
    (tmp_path / "cfg.toml").write_text(tables)
    own = {
        "run": ["--trials", "2", "--seed", "3", "--duration", "5", "--record", str(out / "run.npz")],
        "layout": ["--out", str(out / "layout.png")],
        "tune": ["--duration", "5", "--out", str(out / "tuned"), "--checkpoint", str(out / "ga.ckpt")],
    }[command]
    return [command, "--config", "cfg.toml", *own]


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize(("tables", "needle"), BAD_TABLES, ids=[n.split(":")[0] for _, n in BAD_TABLES])
def test_a_bad_section_exits_2_with_one_line_naming_the_field_and_writes_nothing(
    command, tables, needle, tmp_path, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    args = command_line(command, tables, tmp_path)
    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")}
    res = runner.invoke(app, args, catch_exceptions=False)
    assert_refused(res, needle, tmp_path / "out")
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    # where: the file, for an experiment's cell-by-cell checks the cell; then the field, named once
    where = "exp.toml: (cell 0 \\(4 robots, 8 m, random\\): )?" if command == "sweep" else "cfg.toml: "
    assert re.match(f"error: {where}{re.escape(needle)}", lines[0]), lines[0]
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")} == before


GOOD_TABLES = [
    QUADRANTS,
    DYNAMIC + "[nests.depot]\nspeed = 1.0\ndrift_margin = 0.5\n",
    '[nests]\ncount = 2\nlayout = "custom"\npositions = [[0.0, 0.0], [1.0, 0.0]]\n',
    '[nests]\ncount = 9\nlayout = "grid"\n',
    "[mechanics]\nswitch_period = 5.0\ngive_up_period = 1.5\n",
    '[mechanics]\navoidance = "mpfa"\ncontrol_rate = 10\n',
]


@pytest.mark.parametrize("tables", GOOD_TABLES)
def test_the_same_tables_within_their_ranges_load_as_configuration_and_experiment(tables, tmp_path):
    """The refusals above are the checks', not the tables': within range, a configuration file and an
    experiment file take them, and the experiment's cells are the configuration the file describes."""
    (tmp_path / "cfg.toml").write_text(tables)
    (tmp_path / "exp.toml").write_text(EXPERIMENT + "\n" + tables)
    cfg = load_sim_config(tmp_path / "cfg.toml")
    [cell] = experiment_cells(load_experiment(tmp_path / "exp.toml"))
    assert cell.config.nests == cfg.nests and cell.config.mechanics == cfg.mechanics
    assert cfg.nests != SimConfig().nests or cfg.mechanics != SimConfig().mechanics


def test_an_mpfa_avoidance_is_good_at_its_control_period_and_refused_off_it_by_tick(tmp_path):
    """The tick the refusal names makes the file a good configuration; ``--tick`` off the control period
    over a good file is refused by the same check."""
    good = tmp_path / "cfg.toml"
    good.write_text('[mechanics]\navoidance = "mpfa"\n[trial]\ntick = 0.0625\n')
    cfg = build_config(ConfigOptions(config=good))
    assert cfg.mechanics.avoidance == "mpfa" and cfg.trial.tick == cfg.control_period == 1 / 16
    with pytest.raises(ConfigError, match=re.escape("trial.tick (got 0.1 s) must be the control period")):
        build_config(ConfigOptions(config=good, tick=0.1))
