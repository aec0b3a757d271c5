"""The rules in herd_sim's controller node: its rclpy-free shell, and one round trip over DDS
(state in, force out)."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from herd_sim.control import observe
from herd_sim.episode import HerdSim, make_episode
from herd_sim.params import SimConfig
from herd_sim.controller_shell import ControllerShell, VelocityEstimator
from herd_sim.controllers import make_controller
from herd_sim.worldmodel import FreeSpace

DT_NS = 250_000_000  # one decision: 5 steps x 0.05 s


def _grid_space(world) -> FreeSpace:
    occ = world.occupancy(1.0)
    return FreeSpace.from_occupancy((occ.astype(np.int8) * 100).ravel(), occ.shape[0], occ.shape[1], 1.0)


def test_shell_through_messages_equals_the_in_process_run():
    """Same forces whether the controller gets the World in-process or the grid via the shell."""
    cfg = SimConfig()
    episode = make_episode("filter-0", 4, cfg)
    world = episode.scene.world
    sim = HerdSim([episode], cfg)
    direct = make_controller("complex")
    direct.reset(world, cfg, episode.seed)
    shell = ControllerShell(make_controller("complex"), cfg, seed=99, velocity_source="state")
    shell.set_map(_grid_space(world))
    shell.set_goal(world.goal)
    shell.set_episode({"scenario": "filter-0", "seed": str(episode.seed), "episode": "0", "status": "running",
                       "goal_radius": str(world.goal_radius), "dt": "0.05", "frame_skip": "5"})
    for k in range(60):
        obs = observe(sim, 0)
        expected = direct.act(obs)
        stamp = 1_000_000_000 + k * DT_NS
        assert shell.sheep(stamp, obs.sheep_pos, obs.sheep_vel) is None  # half a state: no answer yet
        decision = shell.shepherd(stamp, obs.shepherd_pos, obs.shepherd_vel)
        assert decision is not None and decision.stamp_ns == stamp
        assert np.array_equal(decision.force, expected)
        assert shell.shepherd(stamp, obs.shepherd_pos, obs.shepherd_vel) is None  # answered once
        sim.step(decision.force[None])
    assert shell.resets == 1


def test_shell_resets_on_a_new_episode_and_estimates_velocities():
    cfg = SimConfig()
    world = make_episode("open", 0, cfg).scene.world
    ctrl = make_controller("simple")
    shell = ControllerShell(ctrl, cfg, seed=0, velocity_source="estimate")
    sheep = np.array([[100.0, 100.0], [110.0, 100.0], [105.0, 108.0]])
    assert shell.sheep(0, sheep) is None and shell.shepherd(0, [60.0, 60.0]) is None  # no goal yet
    shell.set_goal(world.goal)
    shell.set_episode({"scenario": "open", "seed": "0", "episode": "0", "goal_radius": "25.0"})
    assert shell.sheep(DT_NS, sheep) is None
    assert shell.shepherd(DT_NS, [60.0, 60.0]) is not None
    assert shell.resets == 1  # no map: an open world, one reset
    shell.sheep(2 * DT_NS, sheep + [1.0, 0.0])
    shell.shepherd(2 * DT_NS, [60.0, 60.0])
    assert shell.resets == 1
    shell.set_episode({"scenario": "open", "seed": "1", "episode": "1", "goal_radius": "25.0"})
    shell.sheep(3 * DT_NS, sheep)
    shell.shepherd(3 * DT_NS, [60.0, 60.0])
    assert shell.resets == 2
    est = VelocityEstimator()
    assert np.array_equal(est.update(0, sheep), np.zeros_like(sheep))
    assert np.allclose(est.update(DT_NS, sheep + [2.5, 0.0]), [[10.0, 0.0]] * 3)  # px/s
    assert np.array_equal(est.update(DT_NS, sheep), np.zeros_like(sheep))  # stamps must increase
    with pytest.raises(ValueError, match="velocity_source"):
        ControllerShell(ctrl, cfg, velocity_source="guess")


# -- over DDS ------------------------------------------------------------------------------

def _domain_id() -> int:
    env = os.environ.get("HERD_TEST_DOMAIN_ID")
    return int(env) if env else 100 + os.getpid() % 20  # free range: e2e 20-59, bags 60-99, planner 120-209


@pytest.mark.ros
@pytest.mark.parametrize("source", ["state", "estimate"])
def test_node_answers_a_state_with_a_force_over_dds(source):
    rclpy = pytest.importorskip("rclpy")
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PointStamped, WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from herd_sim import messages as m
    from herd_sim.controller_node import ControllerNode
    from herd_sim.topics import events, latched, stream

    LATCHED, EVENTS, STREAM = latched(), events(), stream()

    cfg = SimConfig()
    episode = make_episode("filter-1", 2, cfg)
    world = episode.scene.world
    sim = HerdSim([episode], cfg)
    namespace = f"herd_test_{os.getpid()}_{source}"
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=_domain_id())
    try:
        node = ControllerNode("complex", "complex_rule", namespace=namespace, context=context,
                              parameter_overrides=[Parameter("velocity_source", value=source)])
        fake = rclpy.create_node("fake_sim", namespace=namespace, context=context)
        pubs = {
            "map": fake.create_publisher(type(m.occupancy_grid(world, Time())), "map", LATCHED),
            "goal": fake.create_publisher(PointStamped, "goal", LATCHED),
            "episode": fake.create_publisher(type(m.episode_status({})), "episode", EVENTS),
        }
        state = {
            "sheep/state": fake.create_publisher(type(m.sheep_state_cloud(np.zeros((1, 2)), np.zeros((1, 2)), Time())),
                                                 "sheep/state", STREAM),
            "sheep": fake.create_publisher(type(m.sheep_pose_array(np.zeros((1, 2)), np.zeros((1, 2)), Time())),
                                           "sheep", STREAM),
            "shepherd/odom": fake.create_publisher(type(m.shepherd_odometry(np.zeros(2), np.zeros(2), Time())),
                                                   "shepherd/odom", STREAM),
            "shepherd": fake.create_publisher(type(m.shepherd_pose(np.zeros(2), np.zeros(2), Time())), "shepherd", STREAM),
        }
        forces, subgoals = [], []
        fake.create_subscription(WrenchStamped, "shepherd/force", forces.append, STREAM)
        fake.create_subscription(PointStamped, "subgoal", subgoals.append, STREAM)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        executor.add_node(fake)

        def spin_until(cond, timeout=10.0):
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and not cond():
                executor.spin_once(timeout_sec=0.05)
            return cond()

        assert spin_until(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()))
        wanted = ("sheep/state", "shepherd/odom") if source == "state" else ("sheep", "shepherd")
        assert spin_until(lambda: all(state[k].get_subscription_count() > 0 for k in wanted))
        stamp0 = m.sim_time(0, cfg.world.dt)
        pubs["map"].publish(m.occupancy_grid(world, stamp0))
        pubs["goal"].publish(m.point_stamped(world.goal, stamp0))
        pubs["episode"].publish(m.episode_status({"scenario": "filter-1", "seed": episode.seed, "episode": 0,
                                                  "status": "running", "step": 0, "goal_radius": world.goal_radius,
                                                  "dt": cfg.world.dt, "frame_skip": cfg.episode.frame_skip}))
        spin_until(lambda: node.shell.goal is not None and node.shell.space is not None, 5.0)
        reference = make_controller("complex")
        reference.reset(world, cfg, episode.seed)
        for k in range(3):  # lockstep: publish state k, wait for its force, advance
            s = sim.state
            stamp = m.sim_time(k * cfg.episode.frame_skip, cfg.world.dt)
            state["sheep/state"].publish(m.sheep_state_cloud(s.sheep_pos[0], s.sheep_vel[0], stamp))
            state["sheep"].publish(m.sheep_pose_array(s.sheep_pos[0], s.sheep_vel[0], stamp))
            state["shepherd/odom"].publish(m.shepherd_odometry(s.shepherd_pos[0], s.shepherd_vel[0], stamp))
            state["shepherd"].publish(m.shepherd_pose(s.shepherd_pos[0], s.shepherd_vel[0], stamp))
            assert spin_until(lambda: len(forces) > k), f"no force for state {k}"
            msg = forces[k]
            assert m.time_ns(msg.header.stamp) == m.time_ns(stamp)
            force = np.array([msg.wrench.force.x, msg.wrench.force.y])
            expected = reference.act(observe(sim, 0))
            if source == "state":  # exact velocities: bit-identical to the in-process controller
                assert np.array_equal(force, expected)
            assert np.all(np.isfinite(force)) and np.hypot(*force) <= cfg.shepherd.max_force + 1e-9
            sim.step(force[None])
        assert spin_until(lambda: len(subgoals) >= 3)
        assert m.time_ns(subgoals[-1].header.stamp) == m.time_ns(forces[-1].header.stamp)
        executor.shutdown()
        node.destroy_node()
        fake.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


@pytest.mark.ros
def test_node_rejects_bad_parameters_at_start_up():
    rclpy = pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter

    from herd_sim.controller_node import ControllerNode

    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=_domain_id())
    try:
        for name, value, key in (("velocity_source", "guess", "velocity_source"),
                                 ("controller", "nope", "controller"),
                                 ("params_file", "/nonexistent/file.yaml", "cannot read"),
                                 ("modle", "typo.pt", r"unknown parameter\(s\) \['modle'\]"),
                                 ("planner", "remote", "planner = 'remote' is not allowed"),
                                 ("planner_timeout_s", 61.0, "planner_timeout_s")):
            with pytest.raises(ValueError, match=key):
                ControllerNode("simple", "simple_rule", namespace=f"herd_test_{os.getpid()}_bad", context=context,
                               parameter_overrides=[Parameter(name, value=value)])
    finally:
        rclpy.try_shutdown(context=context)


def test_a_controller_node_warms_its_controller_up_before_it_offers_its_force_topic(monkeypatch):
    """The simulator waits for a force publisher, then gives each decision 2 s: start-up work (a
    cold numba compile takes ~2 s) must come before the publisher, never inside the first decision."""
    rclpy = pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter

    from herd_baselines.base import RuleController
    from herd_sim.controller_node import ControllerNode

    order = []
    monkeypatch.setattr(RuleController, "warm_up", staticmethod(lambda: order.append("warm_up")))
    create = ControllerNode.create_publisher

    def recording(self, msg_type, topic, *args, **kwargs):
        order.append(topic)
        return create(self, msg_type, topic, *args, **kwargs)

    monkeypatch.setattr(ControllerNode, "create_publisher", recording)
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=_domain_id())
    try:
        node = ControllerNode("complex", "complex_rule", namespace=f"herd_test_{os.getpid()}_warm", context=context,
                              parameter_overrides=[Parameter("planner", value="inprocess")])
        assert "warm_up" in order and "shepherd/force" in order, order
        assert order.index("warm_up") < order.index("shepherd/force"), order
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
