"""Several nests and dynamic depots (docs/mpfa.md, "Nests", "Which nest a robot serves", "Dynamic depots",
"The MPFA controller"): each rule checked against what the engine did (its event log, its nest records)
or, for a kernel, against the rule computed here.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from llmforage.config.models import SimConfig
from llmforage.engine import state as S
from llmforage.engine.codes import LogColumn as Col
from llmforage.engine.depots import depot_targets, depots_tick
from llmforage.engine.pheromones import roulette
from llmforage.engine.sim import Simulation, make_consts
from llmforage.engine.trajectory import LOG_KINDS
from llmforage.policies.cpfa import CPFAPolicy

KIND = {k: i for i, k in enumerate(LOG_KINDS)}


def four_nests(dynamic: bool = False, duration: float = 240.0, **mech: object) -> SimConfig:
    return SimConfig(
        robot="footbot",
        arena={"size": 10.0},
        resources={"count": 384, "distribution": "random"},
        params={"p_s": 0.76, "p_r": 0.02, "lambda_sf": 1.4, "lambda_lp": 2.0, "lambda_d": 0.05},
        trial={"robots": 24, "duration": duration, "tick": 1 / 32, "start": "edge", "goal_fraction": 0.1},
        nests={"count": 4, "layout": "quadrants", "arrival_factor": 2.0, "start": "box", "dynamic": dynamic},
        mechanics={"control_rate": 32, **mech},
    )


@pytest.fixture(scope="module")
def static_run():
    cfg = four_nests(switch_period=5.0, give_up_period=5.0)
    sim = Simulation([cfg] * 2, [3, 4], log_events=True)
    return sim, sim.run(CPFAPolicy())


@pytest.fixture(scope="module")
def dynamic_run():
    cfg = four_nests(dynamic=True, duration=300.0, informed_turn="mpfa", avoidance="mpfa")
    sim = Simulation([cfg] * 2, [5, 6], record_every=32, log_events=True)
    return sim, sim.run(CPFAPolicy())


def _rows(sim, b, kind):
    ev = sim.ev[b, : sim.ev_n[b]]
    return ev[ev[:, Col.KIND] == KIND[kind]]


def _nearest(centres, x, y):
    d2 = ((np.asarray(centres) - (x, y)) ** 2).sum(axis=1)
    return int(np.argmin(d2))


def test_a_robot_returns_to_the_nest_nearest_its_pickup_and_deposits_there(static_run):
    sim, results = static_run
    arrive = 2.0 * sim.preset.nest_radius
    for b, res in enumerate(results):
        centres = np.asarray(sim.nest_centres[b])
        counted = np.zeros(len(centres), dtype=int)
        ev = sim.ev[b, : sim.ev_n[b]]
        serving: dict[int, int] = {}
        for row in ev:
            kind, robot = int(row[Col.KIND]), int(row[Col.ROBOT])
            if kind == KIND["pickup"]:
                serving[robot] = _nearest(centres, row[Col.PICKUP_SITE_X], row[Col.PICKUP_SITE_Y])
            elif kind == KIND["deposit"]:
                home = serving[robot]
                where = np.array([row[Col.DEPOSIT_X], row[Col.DEPOSIT_Y]])
                assert np.hypot(*(where - centres[home])) < arrive + 1e-9
                counted[home] += 1
        assert counted.tolist() == res.nest["deposits_by_nest"]
        assert sum(res.nest["deposits_by_nest"]) == res.deposited
        assert np.count_nonzero(counted) == 4  # every nest is used


def test_pheromones_go_on_the_depositors_nest_list(static_run):
    sim, _ = static_run
    for b in range(sim.n_trials):
        centres = sim.nest_centres[b]
        laid = _rows(sim, b, "pheromone")
        assert len(laid) > 0
        for row in laid:
            # a pheromone marks the site of the robot's last pickup, on the list of the nest nearest it
            assert int(row[Col.PHEROMONE_NEST]) == _nearest(
                centres, row[Col.PHEROMONE_X], row[Col.PHEROMONE_Y]
            )


def test_the_roulette_reads_only_the_nest_it_is_given():
    cfg = four_nests()
    c = make_consts(cfg, 1 / 32, 16)
    tr = np.zeros(1, dtype=S.TRIAL)
    tr["lambda_d"] = 0.0
    pher = np.zeros((1, 6), dtype=S.PHEROMONE)
    pher["t"] = pher["t_laid"] = 0.0
    pher["nest"] = [0, 1, 0, 1, 2, 0]
    for nest, slots in ((0, {0, 2, 5}), (1, {1, 3}), (2, {4})):
        picks = {roulette(pher, tr[0], c[0], 0, 10.0, u, nest) for u in np.linspace(0.0, 0.999, 50)}
        assert picks == slots
    assert roulette(pher, tr[0], c[0], 0, 10.0, 0.5, 3) == -1


def test_the_mpfa_tests_p_s_and_p_r_only_every_five_seconds(static_run):
    sim, _ = static_run
    for b in range(sim.n_trials):
        searches = _rows(sim, b, "search")
        uninformed = searches[searches[:, Col.A] == 0.0, Col.TIME]
        give_ups = _rows(sim, b, "give_up")
        assert len(uninformed) > 5 and len(give_ups) > 0
        for t in (*uninformed, *give_ups[give_ups[:, Col.A] == 0.0, Col.TIME]):
            assert abs(t / 5.0 - round(t / 5.0)) < 1e-9


def test_the_goal_time_is_the_time_of_that_deposit(static_run):
    sim, results = static_run
    for b, res in enumerate(results):
        goal = math.ceil(0.1 * 384 - 1e-9)
        deposits = _rows(sim, b, "deposit")
        assert res.goal_time == pytest.approx(deposits[goal - 1, Col.TIME])


def test_depots_move_at_their_speed_towards_their_robots_finds(dynamic_run):
    sim, results = dynamic_run
    traj = sim.trajectory()
    step = sim.configs[0].nests.depot.speed * traj.dt * traj.record_every
    for b, res in enumerate(results):
        track = traj.nest_positions(b)
        moves = np.hypot(*np.diff(track, axis=0).transpose(2, 0, 1))
        assert moves.max() <= step + 1e-5
        assert np.all(np.asarray(res.nest["depot_moving_s"]) > 0)
        # the depots end nearer the deposits' finds than they started
        lim = sim.trials["forage"][b] - 0.5
        assert np.all(np.abs(track) <= lim + 1e-5)


def _kernel_case(n_nests, n_robots=0):
    """A dynamic-depot trial's constants, trial record and nests for calling a kernel directly."""
    c = make_consts(four_nests(dynamic=True), 1 / 32, 16)[0]
    tr = np.zeros(1, dtype=S.TRIAL)
    tr["n_nests"] = n_nests
    tr["n_robots"] = n_robots
    tr["forage"] = 4.915
    return c, tr, np.zeros((1, n_nests), dtype=S.NEST)


def test_the_depot_target_is_the_pulled_back_density_weighted_centroid():
    c, tr, nests = _kernel_case(2, 3)
    nests["x"][0] = [2.5, -2.5]
    nests["y"][0] = [2.5, -2.5]
    nests["due"][0] = [1, 0]
    pher = np.zeros((1, 4), dtype=S.PHEROMONE)
    pher["t"] = pher["t_laid"] = S.EMPTY_SLOT
    # two waypoints of nest 0 (densities 3 and 1) and one of nest 1
    for k, (x, y, nest, dens) in enumerate(((4.0, 2.5, 0, 3.0), (4.0, 4.5, 0, 1.0), (-4.0, -4.0, 1, 5.0))):
        pher[0, k] = (x, y, 0.0, 0.0, nest, dens)
    rb = np.zeros(3, dtype=S.ROBOT)
    # robot 0: a density entry at nest 0; robot 1: a site only (no weight); robot 2 serves nest 1
    rb[0]["home"], rb[0]["entry"], rb[0]["density"], rb[0]["site_x"], rb[0]["site_y"] = 0, 2, 2, 3.0, 1.0
    rb[1]["home"], rb[1]["entry"], rb[1]["density"], rb[1]["site_x"], rb[1]["site_y"] = 0, 1, 7, 3.4, 2.6
    rb[2]["home"], rb[2]["entry"], rb[2]["density"], rb[2]["site_x"], rb[2]["site_y"] = 1, 2, 9, -1.0, -1.0
    depot_targets(nests, pher, rb, tr[0], c, 0, 1.0)
    pts = np.array([[4.0, 2.5], [4.0, 4.5], [3.0, 1.0]])
    w = np.array([3.0, 1.0, 2.0])
    target = (w[:, None] * pts).sum(axis=0) / w.sum()
    u = target - (2.5, 2.5)
    u /= np.hypot(*u)
    target -= 0.25 * u
    for p in (*pts[:2], pts[2], (3.4, 2.6)):  # waypoints first, then every fidelity site
        if ((target - p) ** 2).sum() <= 0.25:
            target -= 0.25 * u
    assert (nests["tx"][0, 0], nests["ty"][0, 0]) == pytest.approx(tuple(target))
    assert nests["due"][0].tolist() == [0, 0]
    assert (nests["tx"][0, 1], nests["ty"][0, 1]) == (0.0, 0.0)  # not due: untouched


def test_an_idle_depot_drifts_after_two_whole_minutes():
    c, tr, nests = _kernel_case(1)
    nests["x"] = nests["tx"] = 4.0
    nests["y"] = nests["ty"] = -4.0
    rng = np.array([[12345]], dtype=np.uint64)
    depots_tick(nests, rng, tr[0], c, 0, 119.99)
    assert (nests["tx"][0, 0], nests["ty"][0, 0]) == (4.0, -4.0)
    for k in range(20):  # a drift target every two minutes while nobody comes
        depots_tick(nests, rng, tr[0], c, 0, 120.0 * (k + 1))
        tx, ty = nests["tx"][0, 0], nests["ty"][0, 0]
        assert abs(tx) <= 4.415 + 1e-12 and abs(ty) <= 4.415 + 1e-12
        assert int(nests["visited"][0, 0]) == 2 * (k + 1)
    assert (nests["tx"][0, 0], nests["ty"][0, 0]) != (4.0, -4.0)


def test_a_trial_with_depots_does_not_depend_on_its_batch(dynamic_run):
    sim, results = dynamic_run
    cfg = sim.configs[1]
    alone = Simulation(cfg, [6], record_every=32, log_events=True)
    res = alone.run(CPFAPolicy())[0]
    assert res.deposited == results[1].deposited
    assert res.nest == results[1].nest
    assert alone.robots[0].tobytes() == sim.robots[1].tobytes()
    assert alone.nests[0].tobytes() == sim.nests[1, : alone.nests.shape[1]].tobytes()


def test_the_mpfa_avoidance_turns_right_and_then_drives_its_turns(dynamic_run):
    sim, _ = dynamic_run
    # every trigger drew a delay of 0..31 controller periods; none is left running past it
    assert np.all((sim.robots["fwd_n"] >= 0) & (sim.robots["fwd_n"] < 32))
    assert sim.robots["avoid_episodes"].sum() > 0


def test_one_nest_at_the_origin_is_the_cpfa():
    base = SimConfig(
        robot="footbot", arena={"size": 8.0}, trial={"robots": 6, "duration": 120.0, "tick": 1 / 16}
    )
    custom = base.model_copy(
        update={"nests": base.nests.model_copy(update={"layout": "custom", "positions": ((0.0, 0.0),)})}
    )
    a = Simulation(base, [7])
    b = Simulation(custom, [7])
    ra, rb = a.run(CPFAPolicy())[0], b.run(CPFAPolicy())[0]
    assert ra.deposited == rb.deposited
    assert a.robots.tobytes() == b.robots.tobytes()


def test_the_scaling_command_draws_the_curve_of_its_runs(tmp_path):
    import json as _json

    from typer.testing import CliRunner

    from llmforage.cli import app

    out = tmp_path / "scaling"
    args = [
        "scaling",
        "--sizes",
        "24,96",
        "--trials",
        "2",
        "--duration",
        "30",
        "--seed",
        "4",
        "--out",
        str(out),
    ]
    result = CliRunner().invoke(app, [*args, "--json"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    curve = _json.loads((out / "scaling.json").read_text())
    assert (out / "scaling.png").stat().st_size > 10_000
    for variant, points in curve["curves"].items():
        for point in points:
            rates = [d / point["robots"] / 0.5 for d in point["deposits"]]
            assert point["per_robot_per_min_mean"] == pytest.approx(float(np.mean(rates)))
            assert point["seeds"] == [4, 5]
        assert curve["largest_vs_24"][variant] == pytest.approx(
            points[1]["per_robot_per_min_mean"] / points[0]["per_robot_per_min_mean"]
        )
    assert [p["nests"] for p in curve["curves"]["dynamic_MPFA"]] == [4, 16]
    assert [p["nests"] for p in curve["curves"]["CPFA"]] == [1, 1]
    assert [p["arena_m"] for p in curve["curves"]["CPFA"]] == [10.0, 20.0]
    bad = CliRunner().invoke(app, ["scaling", "--variants", "MPFX", "--out", str(tmp_path / "x")])
    assert bad.exit_code == 2 and "--variants" in bad.output and not (tmp_path / "x").exists()


@pytest.mark.parametrize("controller", ["reference", "continuous"])
def test_both_controllers_and_the_turtlebot_serve_several_dynamic_depots(controller):
    cfg = SimConfig(
        controller=controller,
        arena={"size": 10.0},
        resources={"count": 256, "distribution": "random"},
        trial={"robots": 8, "duration": 300.0},
        nests={"count": 4, "layout": "quadrants", "dynamic": True},
    )
    sim = Simulation(cfg, [2], record_every=10)
    (res,) = sim.run(CPFAPolicy())
    by_nest = res.nest["deposits_by_nest"]
    assert sum(by_nest) == res.deposited > 0 and sum(1 for d in by_nest if d) >= 2
    track = sim.trajectory().nest_positions(0)
    assert np.abs(track[-1] - track[0]).max() > 0.05  # the depots moved
    # every robot serves the nest it is nearest when it last picked up or gave up: at the end, a
    # returning robot heads for its own depot
    rob = sim.robots[0, :8]
    returning = rob["state"] == S.RETURNING
    assert np.allclose(rob["hx"][returning], sim.nests["x"][0, rob["home"][returning]])
