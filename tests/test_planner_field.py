"""Controllers on the planner node's field, in-process (no DDS): the node shell handing the DQN and
a rule the field as the planner node publishes it gives the in-process decisions bit for bit,
without building a planner of their own; a field of other parameters is refused, naming both."""

from __future__ import annotations

import numpy as np
import pytest

from herd_planner.field_io import field_messages
from herd_planner.geodesic import Planner
from herd_planner.params import PlannerParams, load_params
from herd_planner.roadmap import FreeSpace as PlannerSpace
from herd_sim.control import observe
from herd_sim.controller_shell import ControllerShell
from herd_sim.controllers import make_controller
from herd_sim.episode import EpisodeSpec, HerdSim, make_episode
from herd_sim.messages import status_values
from herd_sim.params import SimConfig
from herd_sim.planning import FIELD_CLOUDS, FieldAssembler, raster_key
from herd_sim.scenarios import Scene
from herd_sim.world import World
from herd_sim.worldmodel import FreeSpace

DT_NS = 250_000_000


def published_field(world, params: PlannerParams | None = None):
    """The PlannerField a controller node assembles from the planner node's messages for ``world``."""
    blocked = world.occupancy(1.0) != 0
    field = Planner(PlannerSpace.from_occupancy(blocked, 1.0), params or load_params()).field(world.goal)
    *clouds, info = field_messages(field, raster_key(blocked))
    asm = FieldAssembler()
    for name, msg in zip(FIELD_CLOUDS, clouds):
        asm.add_cloud(name, msg)
    return asm.add_info(status_values(info))


def grid_space(world) -> FreeSpace:
    occ = world.occupancy(1.0)
    return FreeSpace.from_occupancy((occ.astype(np.int8) * 100).ravel(), occ.shape[0], occ.shape[1], 1.0)


def run_both(make, episode, field, decisions, cfg=None):
    """Drive one controller in-process and one through the node shell given ``field``; returns
    (the shell, the shell's controller, the in-process subgoals, the shell's subgoals)."""
    cfg = cfg or SimConfig()
    world = episode.scene.world
    sim = HerdSim([episode], cfg)
    direct = make()
    direct.reset(world, cfg, episode.seed)
    ctrl = make()
    shell = ControllerShell(ctrl, cfg, planner="node", planner_timeout_s=5.0)
    shell.set_map(grid_space(world))
    shell.set_goal(world.goal)
    shell.set_episode({"scenario": episode.scene.kind, "seed": str(episode.seed), "episode": "0",
                       "goal_radius": str(world.goal_radius)})
    shell.set_field(field)
    subs = ([], [])
    for k in range(decisions):
        obs = observe(sim, 0)
        expected = direct.act(obs)
        stamp = 1_000_000_000 + k * DT_NS
        shell.sheep(stamp, obs.sheep_pos, obs.sheep_vel)
        decision = shell.shepherd(stamp, obs.shepherd_pos, obs.shepherd_vel)
        assert decision is not None and np.array_equal(decision.force, expected), k
        subs[0].append(np.asarray(direct.subgoal, dtype=float))
        subs[1].append(decision.subgoal)
        sim.step(decision.force[None])
    return shell, ctrl, np.array(subs[0]), np.array(subs[1])


def _no_own_planner(monkeypatch):
    """Any in-process planner built from here on fails the test."""
    from herd_baselines.navigation import PlannerRoadmap
    from herd_policy.observation import MapRaster

    def refuse(*_args, **_kw):
        raise AssertionError("an in-process planner was built although the planner's field was given")

    monkeypatch.setattr(MapRaster, "planner", refuse)
    monkeypatch.setattr(PlannerRoadmap, "planner", property(refuse))


@pytest.fixture(scope="module")
def filter1():
    episode = make_episode("filter-1", 0)
    return episode, published_field(episode.scene.world)


@pytest.mark.parametrize("name", ["dqn", "complex"])
def test_the_planner_nodes_field_gives_the_in_process_decisions(name, filter1, tiny_model, monkeypatch):
    episode, field = filter1
    make = (lambda: make_controller("dqn", model=str(tiny_model))) if name == "dqn" else (lambda: make_controller(name))
    cfg = SimConfig()
    shell, ctrl, ref_subs, subs = run_both(make, episode, field, 40)
    assert shell.episode_status["planner_source"] == "node"
    assert np.array_equal(ref_subs, subs)
    # and with the planner out of reach, the field alone answers (a second shell episode)
    _no_own_planner(monkeypatch)
    ctrl2 = make()
    shell2 = ControllerShell(ctrl2, cfg, planner="node")
    shell2.set_map(grid_space(episode.scene.world))
    shell2.set_goal(episode.scene.world.goal)
    shell2.set_field(field)
    sim = HerdSim([episode], cfg)
    for k in range(10):
        obs = observe(sim, 0)
        shell2.sheep(k * DT_NS, obs.sheep_pos, obs.sheep_vel)
        d = shell2.shepherd(k * DT_NS, obs.shepherd_pos, obs.shepherd_vel)
        sim.step(d.force[None])
    assert shell2.episode_status["planner_source"] == "node"


@pytest.mark.parametrize("name", ["dqn", "complex"])
def test_a_field_of_other_planner_parameters_is_refused_naming_both(name, tiny_model):
    episode = make_episode("filter-0", 1)
    field = published_field(episode.scene.world, load_params().replace(n_nodes=300))
    make = (lambda: make_controller("dqn", model=str(tiny_model))) if name == "dqn" else (lambda: make_controller(name))
    shell, _, ref_subs, subs = run_both(make, episode, field, 10)
    st = shell.episode_status
    assert st["planner_source"] == "fallback" and st["planner_fallbacks"] == 1
    assert "n_nodes = 300 (planner node) vs 500" in st["planner_reason"]
    assert np.array_equal(ref_subs, subs)  # in-process with its own parameters


def test_an_unreachable_goal_gives_the_in_process_answer_goal_and_infinite_distance(tiny_model):
    walls = (np.array([[150.0, 150.0], [250.0, 150.0], [250.0, 160.0], [150.0, 160.0]]),
             np.array([[150.0, 150.0], [160.0, 150.0], [160.0, 250.0], [150.0, 250.0]]))
    world = World(250.0, 250.0, walls, goal=np.array([205.0, 205.0]), goal_radius=20.0)
    base = make_episode("open", 3)
    scene = Scene("walled", 0, world, base.scene.flock_start, base.scene.shepherd_start)
    episode = EpisodeSpec(scene, base.initial, base.behavior)
    field = published_field(world)
    shell, ctrl, ref_subs, subs = run_both(lambda: make_controller("dqn", model=str(tiny_model)), episode, field, 15)
    assert shell.episode_status["planner_source"] == "node"
    assert np.all(subs == world.goal) and np.array_equal(ref_subs, subs)
    assert ctrl.last_geodesic == float("inf")
