"""Experiment files (config.experiment): the presets, the grid, policies by kind, and bad input that names
the field and its allowed values."""

from __future__ import annotations

import pytest

from llmforage.config import ConfigError, SimConfig
from llmforage.config.experiment import load_experiment, parse_experiment
from llmforage.config.models import MechanicsConfig, NestConfig
from llmforage.config.presets import paper_grid
from llmforage.experiments.sweep import experiment_cells

BASE = """
[experiment]
name = "t"
trials = 3
duration = 60.0

[grid]
robots = [4]
arenas = [6.0]
distributions = ["random"]

[[policies]]
name = "GA-CPFA"
kind = "cpfa"
"""


def test_paper_preset_is_the_papers_protocol():
    loaded = load_experiment("paper")
    spec = loaded.spec
    assert spec.experiment.trials == 10 and spec.experiment.duration == 1200.0
    cells = spec.grid.cells()
    assert len(cells) == 36
    # the paper's order and cells: exactly config.presets.paper_grid()
    expected = [(c.trial.robots, c.arena.size, c.resources.distribution) for c in paper_grid()]
    assert cells == expected
    protocol = [f"GA-CPFA protocol seed {n}" for n in range(5)]
    assert [p.name for p in spec.policies] == [
        "LLM-Foraging", "GA-CPFA warm-started", *protocol, "GA-CPFA per-config", "CPFAExample", "rules",
    ]  # fmt: skip
    llm = spec.policy("LLM-Foraging")
    assert (llm.backend, llm.model, llm.latency, llm.timeout) == ("openai", "gpt-5-mini", "fixed:6.6", 30.0)
    assert spec.baseline == "GA-CPFA warm-started"
    assert spec.policy("GA-CPFA warm-started").params == "shipped"
    assert [spec.policy(name).params for name in protocol] == [f"paper-protocol-{n}" for n in range(5)]
    assert spec.policy("GA-CPFA per-config").params_dir == "shipped"
    assert spec.roles == ("GA-CPFA per-config", ["GA-CPFA warm-started", *protocol, "GA-CPFA per-config",
                                                 "CPFAExample", "rules"])  # fmt: skip
    assert spec.seeds == list(range(10))
    assert len(loaded.sha256) == 64


def test_transfer_preset_runs_every_baseline_on_the_paper_grid():
    spec = load_experiment("transfer").spec
    assert spec.grid.cells() == load_experiment("paper").spec.grid.cells()
    assert (spec.experiment.trials, spec.experiment.duration) == (10, 1200.0)
    params = {p.name: getattr(p, "params", None) for p in spec.policies if p.kind == "cpfa"}
    assert params == {
        **{f"GA-CPFA protocol seed {n}": f"paper-protocol-{n}" for n in range(5)},
        "GA-CPFA warm-started": "shipped",
        "CPFAExample": "cpfa-example",
    }
    assert {p.kind for p in spec.policies} == {"cpfa", "cpfa-per-config", "rules", "llm", "learned"}
    assert spec.policy("LLM-Foraging").backend == "embedded"
    assert spec.policy("learned").weights == "shipped"
    assert spec.experiment.oracle == "GA-CPFA per-config" and spec.roles[0] == "GA-CPFA per-config"
    # the learned policy, like the LLM, is compared with the baselines (it is trained on one cell too)
    assert not {"LLM-Foraging", "learned"} & set(spec.roles[1]) and len(spec.roles[1]) == 9


@pytest.mark.parametrize("preset", ["paper", "transfer"])
def test_every_named_set_of_the_presets_loads_for_every_cell(preset):
    from llmforage.config import load_params
    from llmforage.config.named_params import PER_CONFIG_DIR, protocol_params_path
    from llmforage.experiments.sweep import experiment_cells, policy_params

    loaded = load_experiment(preset)
    cells = experiment_cells(loaded)
    per_config = next(p for p in loaded.spec.policies if p.kind == "cpfa-per-config")
    tuned = {c.label: policy_params(loaded, per_config, c) for c in cells}
    assert tuned == {c.label: load_params(PER_CONFIG_DIR / f"{c.label}.toml") for c in cells}
    assert len(set(tuned.values())) > 1  # each cell its own GA's parameters
    for n in range(5):
        spec = loaded.spec.policy(f"GA-CPFA protocol seed {n}")
        assert policy_params(loaded, spec, cells[0]) == load_params(protocol_params_path(n))


def test_a_misspelt_parameter_set_is_refused_with_the_names():
    for bad in ("paper-protocol-9", "shiped", "ga_cpfa"):
        with pytest.raises(ConfigError) as info:
            parse_experiment(BASE.replace('kind = "cpfa"', f'kind = "cpfa"\nparams = "{bad}"'), "exp.toml")
        message = str(info.value)
        assert "policies.0" in message and bad in message
        assert all(
            name in message for name in ("shipped", "cpfa-example", "paper-protocol-0", "paper-protocol-4")
        )
    # a learned policy's parameters are checked as every other kind's
    with pytest.raises(ConfigError, match="shiped"):
        parse_experiment(BASE.replace('kind = "cpfa"', 'kind = "learned"\nparams = "shiped"'), "exp.toml")
    # a path is a path (relative to the file), even when it does not exist yet
    loaded = parse_experiment(BASE.replace('kind = "cpfa"', 'kind = "cpfa"\nparams = "tuned/ga.toml"'))
    assert loaded.spec.policies[0].params == "tuned/ga.toml"


def test_oracle_and_baselines_must_be_policy_names():
    two = BASE + '\n[[policies]]\nname = "rules"\nkind = "rules"\n'
    spec = parse_experiment(two.replace("duration = 60.0", 'duration = 60.0\nbaselines = ["rules"]')).spec
    assert spec.roles == (None, ["rules"])
    for edit, needle in (
        ('oracle = "nobody"', "experiment.oracle"),
        ('baselines = ["nobody"]', "baselines[0]"),
    ):
        with pytest.raises(ConfigError, match=needle.replace("[", r"\[")):
            parse_experiment(two.replace("duration = 60.0", f"duration = 60.0\n{edit}"))


def test_quick_preset_is_small():
    spec = load_experiment("quick").spec
    n = len(spec.grid.cells()) * spec.experiment.trials * spec.experiment.duration
    assert n <= 2 * 3 * 300
    assert {p.kind for p in spec.policies} == {"cpfa", "rules", "llm"}
    assert spec.policy("LLM-Foraging").backend == "embedded"


def test_explicit_grid_is_the_product_in_the_papers_order():
    text = BASE.replace("robots = [4]", "robots = [4, 8]").replace('["random"]', '["random", "clustered"]')
    cells = parse_experiment(text).spec.grid.cells()
    assert cells == [(4, 6.0, "random"), (8, 6.0, "random"), (4, 6.0, "clustered"), (8, 6.0, "clustered")]


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (("trials = 3", "trials = 0"), "experiment.trials"),
        (("trials = 3", "trials = 3\nspeed = 2"), "experiment.speed"),
        (("robots = [4]", "robots = [0]"), "grid.robots"),
        (('distributions = ["random"]', 'distributions = ["spiral"]'), "grid.distributions"),
        (("robots = [4]\n", ""), "grid"),
        (('kind = "cpfa"', 'kind = "oracle"'), "policies.0"),
        (('kind = "cpfa"', 'kind = "cpfa"\nbackend = "openai"'), "policies.0.cpfa.backend"),
        (('kind = "cpfa"', 'kind = "llm"\nlatency = "sometimes"'), "policies.0.llm.latency"),
        (('kind = "cpfa"', 'kind = "llm"\ntimeout = -1'), "policies.0.llm.timeout"),
        (('kind = "cpfa"', 'kind = "llm"\nmax_failure_rate = 1.5'), "policies.0.llm.max_failure_rate"),
        (('kind = "cpfa"', 'kind = "llm"\nresponse_format = "yaml"'), "policies.0.llm.response_format"),
        (
            ('kind = "cpfa"', 'kind = "llm"\nresponse_format = "text"'),
            "applies to backend 'openai-compatible'",
        ),
        (("duration = 60.0", 'duration = 60.0\nbaseline = "nobody"'), "baseline"),
        (('name = "t"', 'name = "a b/c"'), "experiment.name"),
    ],
)
def test_bad_experiment_files_name_the_field(edit, needle):
    text = BASE.replace(*edit)
    assert text != BASE
    with pytest.raises(ConfigError) as info:
        parse_experiment(text, "exp.toml")
    assert needle in str(info.value) and "exp.toml" in str(info.value)


def test_duplicate_policy_names_and_preset_with_lists_are_refused():
    with pytest.raises(ConfigError, match="unique"):
        parse_experiment(BASE + '\n[[policies]]\nname = "GA-CPFA"\nkind = "rules"\n')
    with pytest.raises(ConfigError, match="not both"):
        parse_experiment(BASE.replace("[grid]", '[grid]\npreset = "paper"'))


def test_missing_and_binary_files_fail_clearly(tmp_path):
    with pytest.raises(ConfigError, match="no such experiment file"):
        load_experiment(tmp_path / "nope.toml")
    bad = tmp_path / "bin.toml"
    bad.write_bytes(b"\x00\xff\xfe\x00")
    with pytest.raises(ConfigError):
        load_experiment(bad)
    broken = tmp_path / "broken.toml"
    broken.write_text("[experiment\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_experiment(broken)


def test_relative_paths_resolve_from_the_file(tmp_path):
    (tmp_path / "sub").mkdir()
    path = tmp_path / "sub" / "exp.toml"
    path.write_text(BASE.replace('kind = "cpfa"', 'kind = "cpfa"\nparams = "tuned.toml"'))
    loaded = load_experiment(path)
    assert loaded.resolve("tuned.toml") == tmp_path / "sub" / "tuned.toml"


MPFA_TABLES = """
[nests]
count = 4
layout = "quadrants"
arrival_factor = 2.0
dynamic = true

[nests.depot]
speed = 0.05

[mechanics]
switch_period = 5.0
give_up_period = 5.0
informed_turn = "mpfa"
"""


def test_nests_mechanics_goal_and_clusters_reach_every_cell():
    """An experiment's [nests] (with [nests.depot]) and [mechanics] are the configuration's tables of the
    same names, ``experiment.goal_fraction`` and ``grid.clusters`` its trial.goal_fraction and
    resources.clusters, in every cell; each cell lays its nests out in its own arena."""
    text = (
        BASE.replace("arenas = [6.0]", "arenas = [6.0, 10.0]")
        .replace("duration = 60.0", "duration = 60.0\ngoal_fraction = 0.88")
        .replace('distributions = ["random"]', 'distributions = ["clustered"]\nclusters = 6')
        + MPFA_TABLES
    )
    loaded = parse_experiment(text, "exp.toml")
    cells = experiment_cells(loaded)
    assert [c.config.arena.size for c in cells] == [6.0, 10.0]
    for cell in cells:
        cfg = cell.config
        assert cfg.nests == loaded.spec.nests and cfg.mechanics == loaded.spec.mechanics
        assert (cfg.nests.count, cfg.nests.dynamic, cfg.nests.depot.speed) == (4, True, 0.05)
        assert cfg.nests.depot.pullback == NestConfig().depot.pullback  # the rest: Dynamic_MPFA's
        assert (cfg.mechanics.switch_period, cfg.mechanics.informed_turn) == (5.0, "mpfa")
        assert cfg.mechanics.avoidance == MechanicsConfig().avoidance
        assert (cfg.trial.goal_fraction, cfg.resources.clusters) == (0.88, 6)
        quarter = cfg.arena.size / 4
        assert sorted(cfg.nests.centres(cfg.arena.size)) == sorted(
            (sx * quarter, sy * quarter) for sx in (1, -1) for sy in (1, -1)
        )
    # the sections are hashed where they are used, and leave the hash of a cell without them alone
    plain = experiment_cells(parse_experiment(BASE))[0].config
    assert (plain.nests, plain.mechanics) == (NestConfig(), MechanicsConfig())
    assert plain.trial.goal_fraction is None and plain.resources.clusters == 4
    bare = SimConfig(
        arena={"size": 6.0},
        resources={"count": plain.resources.count, "distribution": "random"},
        trial={"robots": 4, "duration": 60.0},
    )
    assert plain.config_hash() == bare.config_hash()
    first = cells[0].config
    without = first.model_copy(update={"nests": NestConfig(), "mechanics": MechanicsConfig()})
    assert first.config_hash() != without.config_hash()


@pytest.mark.parametrize(
    ("tables", "needle"),
    [
        ("[nests]\ncounts = 4\n", "nests.counts: unknown key"),
        ("[nests.depot]\nsped = 0.1\n", "nests.depot.sped: unknown key"),
        ("[mechanics]\nperiod = 5.0\n", "mechanics.period: unknown key"),
        ("[mechanics.avoid]\nturn = 1\n", "mechanics.avoid: unknown key"),
        ("[experiment.nests]\ncount = 4\n", "experiment.nests: unknown key"),
        ("[grid.nests]\ncount = 4\n", "grid.nests: unknown key"),
        ('[nests]\ncount = 4\nlayout = "quadrants"\n[nests.depot]\nspeed = 1.5\n', "nests.depot.speed:"),
        ("[grid]\nclusters = 0\n", "grid.clusters:"),
    ],
)
def test_an_unknown_or_bad_key_inside_the_new_tables_is_refused_by_its_dotted_name(tables, needle):
    text = BASE + tables if not tables.startswith("[grid]") else BASE.replace("[grid]", tables.strip())
    with pytest.raises(ConfigError) as info:
        parse_experiment(text, "exp.toml")
    assert f"exp.toml: {needle}" in str(info.value), str(info.value)


def test_a_bad_goal_fraction_is_refused_by_its_dotted_name():
    with pytest.raises(ConfigError, match=r"exp.toml: experiment.goal_fraction: .*allowed \(0, 1\]"):
        parse_experiment(BASE.replace("duration = 60.0", "duration = 60.0\ngoal_fraction = 1.5"), "exp.toml")
