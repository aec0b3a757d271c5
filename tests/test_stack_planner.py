"""The planner node in the loop, over DDS with real processes: controllers take the planner node's
geodesic field (latched ``planner/field*``) and the lockstep run equals the in-process one; and
the faults: a planner that comes late, dies mid-episode, is slow, or faces an unreachable goal.

Domains 210-216 (other files: faults 217-229, e2e 20-59, bags 60-99, controller node 100-119, planner 120-209, 230-231).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from herd_sim.control import run_episodes
from herd_sim.episode import make_episode
from herd_sim.params import SimConfig

pytestmark = pytest.mark.ros

_DOMAINS = iter(range(210, 217))  # tests/test_faults.py: 217-229


def bringup(tmp_path, *args, timeout=150):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "herd_sim.bringup", "--out", str(out), "--domain-id", str(next(_DOMAINS)), *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    return proc, summary, out


def in_process(make, kind, seeds, max_steps=None, fear=None):
    cfg = SimConfig()
    if max_steps:
        cfg = cfg.replace(episode={"max_steps": max_steps})
    if fear is not None:
        cfg = cfg.replace(sheep={"fear": float(fear)}, randomization={"fear": None})
    results, _ = run_episodes([make_episode(kind, s, cfg) for s in seeds], make, cfg)
    return results


def assert_equal_run(ep, ref):
    assert (ep["status"], int(ep["steps"])) == (ref.status, ref.steps)
    assert float(ep["shepherd_path_m"]) == pytest.approx(ref.shepherd_path_m, abs=1e-6)
    assert int(ep["missed_decisions"]) == 0


# -- equality (the tiny DQN through the planner node: tests/test_stack_e2e.py) ---------------------
def test_the_shipped_dqn_with_the_planner_node_succeeds_on_filter1_seed0_in_612_steps(tmp_path):
    from herd_policy.controller import DQNController

    # A planner timeout above CI's worst field latency (the DQN's model loading and the planner's
    # field share the cores; at the default 1.5 s the field once came 0.35 s late, a fallback), and
    # the simulator's decision timeout above that: the controller holds the first state unanswered
    # while it waits, and a wait past the default 2 s held a zero force for the first decision
    # (CI, session 21: 767 steps).
    proc, summary, _ = bringup(tmp_path, "--controller", "dqn", "--scenario", "filter-1", "--seed", "0",
                               "--param", "planner_timeout_s:=10.0", "--sim-param", "decision_timeout_s:=15.0")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (ep,) = summary["episodes"]
    assert (ep["status"], ep["steps"], ep["planner_source"], ep["missed_decisions"]) == ("success", "612", "node", "0"), ep
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the policy node: batch 1 gains nothing from more, and loses much on shared cores
    try:
        (ref,) = in_process(lambda: DQNController(), "filter-1", [0])
    finally:
        torch.set_num_threads(threads)
    assert_equal_run(ep, ref)


def test_the_complex_rule_node_on_the_planner_nodes_field_equals_in_process(tmp_path):
    from herd_sim.controllers import make_controller

    proc, summary, out = bringup(tmp_path, "--controller", "complex", "--scenario", "filter-1", "--seed", "0",
                                 "--max-steps", "1000")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (ep,) = summary["episodes"]
    assert ep["planner_source"] == "node"
    (ref,) = in_process(lambda: make_controller("complex"), "filter-1", [0], 1000)
    assert_equal_run(ep, ref)
    assert "field published" in (out / "planner.log").read_text()


# -- faults: real processes ----------------------------------------------------------------------
def _exe(pkg, name):
    from ament_index_python.packages import get_package_prefix

    return str(Path(get_package_prefix(pkg)) / "lib" / pkg / name)


def _start(argv, log: Path, env):
    return subprocess.Popen(argv, stdout=open(log, "w"), stderr=subprocess.STDOUT, env=env, start_new_session=True)


def _stop(*procs):
    for p in procs:
        if p is not None and p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


class Listener:
    """The test's window on the graph: episode ends, the controller's per-episode status, forces."""

    def __init__(self, env):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticStatus
        from geometry_msgs.msg import WrenchStamped
        from rclpy.executors import SingleThreadedExecutor

        from herd_sim import topics
        from herd_sim.messages import status_values

        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
        self.node = rclpy.create_node("listener", namespace="herd", context=self.ctx)
        self.episodes, self.status, self.forces = [], {}, []
        self.node.create_subscription(DiagnosticStatus, topics.EPISODE, lambda m: self.episodes.append(status_values(m)),
                                      topics.events())
        self.node.create_subscription(DiagnosticStatus, topics.CONTROLLER_STATUS,
                                      lambda m: self.status.__setitem__(status_values(m)["episode"], status_values(m)),
                                      topics.events())
        self.node.create_subscription(WrenchStamped, topics.FORCE, self.forces.append, topics.stream())
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def ends(self):
        return [v for v in self.episodes if v.get("status") not in ("running", "finished")]

    def finished(self):
        return any(v.get("status") == "finished" for v in self.episodes)

    def spin_until(self, cond, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not cond():
            self.ex.spin_once(timeout_sec=0.05)
        return cond()

    def close(self):
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.ctx)


def _sim_argv(scenario, seed, episodes, max_steps, *extra):
    return [_exe("herd_sim", "simulator"), "--ros-args", "-p", f"scenario:={scenario}", "-p", f"seed:={seed}",
            "-p", f"episodes:={episodes}", "-p", f"max_steps:={max_steps}", *extra]


def test_a_controller_up_5s_before_the_planner_waits_then_plans_in_process_and_then_takes_the_field(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(next(_DOMAINS)))
    lst = Listener(env)
    ctl = sim = planner = None
    try:
        ctl = _start([_exe("herd_sim", "controller"), "complex"], tmp_path / "controller.log", env)
        # open, fear 0: every episode runs to its step limit; seed 2's goal differs from seed 1's
        sim = _start(_sim_argv("open", 1, 3, 3000, "-p", "fear:=0.0"), tmp_path / "simulator.log", env)
        t0 = time.monotonic()
        # At least 5 s, and until the controller has answered (it answers only after its wait for a
        # field has timed out), so a slow start under load cannot let the planner in first.
        lst.spin_until(lambda: time.monotonic() - t0 > 5.0 and len(lst.forces) > 0, 90.0)
        planner = _start([_exe("herd_planner", "planner")], tmp_path / "planner.log", env)
        assert lst.spin_until(lst.finished, 120), (tmp_path / "simulator.log").read_text()[-3000:]
        lst.spin_until(lambda: len(lst.status) >= 3, 5.0)
        first, last = lst.status["0"], lst.status["2"]
        assert first["planner_source"] == "fallback" and "planner_timeout_s = 1.5 s" in first["planner_reason"]
        assert float(first["planner_wait_s"]) >= 1.5 and first["planner_timeouts"] == "1"
        # The planner needs a few seconds to come up: the second episode may still fall back (how
        # fast the first one runs depends on the machine); by the third it serves the field.
        assert last["planner_source"] == "node" and last["planner_fallbacks"] in ("1", "2"), last
        assert [int(v["steps"]) for v in lst.ends()] == [3000, 3000, 3000]  # every episode ran to its limit
        log = (tmp_path / "controller.log").read_text()
        assert log.count("planning in-process for this episode") == int(last["planner_fallbacks"]), log
        assert sim.wait(timeout=30) == 0
    finally:
        _stop(ctl, sim, planner)
        lst.close()


def test_a_planner_killed_mid_episode_leaves_the_episode_on_its_field_and_the_next_one_falls_back(tmp_path):
    from herd_sim.controllers import make_controller

    env = dict(os.environ, ROS_DOMAIN_ID=str(next(_DOMAINS)))
    lst = Listener(env)
    ctl = sim = planner = None
    try:
        planner = _start([_exe("herd_planner", "planner")], tmp_path / "planner.log", env)
        # A new participant's endpoints reach another one within ~0.2 s, or after ~2.5 s when a
        # discovery message is lost (Fast DDS on loopback, measured): the waits are long enough
        # for that, and the simulator's decision timeout longer than them.
        ctl = _start([_exe("herd_sim", "controller"), "complex", "--ros-args", "-p", "planner_timeout_s:=8.0"],
                     tmp_path / "controller.log", env)
        assert lst.spin_until(lambda: lst.node.count_publishers("/herd/planner/field/info") > 0
                              and lst.node.count_publishers("/herd/shepherd/force") > 0, 30)
        # fences-3: the gaps (the map) change with the seed, so episode 2 needs a new field
        sim = _start(_sim_argv("fences-3", 0, 2, 1500, "-p", "decision_timeout_s:=10.0", "-p", "controller_loss_s:=20.0"),
                     tmp_path / "simulator.log", env)
        assert lst.spin_until(lambda: "0" in lst.status and len(lst.forces) >= 20, 60)
        assert lst.status["0"]["planner_source"] == "node"
        os.killpg(planner.pid, signal.SIGKILL)
        planner.wait()
        killed_after = len(lst.forces)
        assert lst.spin_until(lst.finished, 120), (tmp_path / "simulator.log").read_text()[-3000:]
        lst.spin_until(lambda: "1" in lst.status, 5.0)
        ends = lst.ends()
        assert len(ends) == 2 and killed_after < int(ends[0]["steps"]) // 5  # killed mid-episode
        ref = in_process(lambda: make_controller("complex"), "fences-3", [0], 1500)[0]
        assert_equal_run(ends[0], ref)  # the episode completed on the field it had: as in-process
        second = lst.status["1"]
        assert second["planner_source"] == "fallback" and second["planner_timeouts"] == "1"
        assert int(ends[1]["steps"]) > 0 and sim.wait(timeout=30) == 0
    finally:
        _stop(ctl, sim, planner)
        lst.close()


def test_a_slow_planner_is_a_fallback_and_its_late_field_serves_the_next_episode(tmp_path):
    """The test itself plays a planner whose field comes after the controller gave up waiting."""
    from geometry_msgs.msg import PointStamped
    from nav_msgs.msg import OccupancyGrid

    from herd_planner.field_io import field_messages
    from herd_planner.geodesic import Planner
    from herd_planner.params import load_params
    from herd_planner.roadmap import FreeSpace
    from herd_sim import topics
    from herd_sim.messages import grid_to_array
    from herd_sim.planning import raster_key
    from diagnostic_msgs.msg import DiagnosticStatus
    from sensor_msgs.msg import PointCloud2

    env = dict(os.environ, ROS_DOMAIN_ID=str(next(_DOMAINS)))
    lst = Listener(env)
    got = {}
    lst.node.create_subscription(OccupancyGrid, topics.MAP, lambda m: got.setdefault("map", (m, time.monotonic())),
                                 topics.latched())
    lst.node.create_subscription(PointStamped, topics.GOAL, lambda m: got.setdefault("goal", m), topics.latched())
    pubs = [lst.node.create_publisher(PointCloud2, topics.PLANNER_FIELD, topics.latched()),
            lst.node.create_publisher(PointCloud2, topics.PLANNER_FIELD_CHAIN, topics.latched()),
            lst.node.create_publisher(PointCloud2, topics.PLANNER_FIELD_EXPLICIT, topics.latched()),
            lst.node.create_publisher(DiagnosticStatus, topics.PLANNER_FIELD_INFO, topics.latched())]
    ctl = sim = None
    try:
        ctl = _start([_exe("herd_sim", "controller"), "complex"], tmp_path / "controller.log", env)
        # seeds 0, 1 of filter-0: one map and goal; fear 0: each episode runs to its step limit
        sim = _start(_sim_argv("filter-0", 0, 2, 2500, "-p", "fear:=0.0"), tmp_path / "simulator.log", env)
        assert lst.spin_until(lambda: "map" in got and "goal" in got, 60)
        msg, _ = got["map"]
        blocked, _, _ = grid_to_array(msg)
        goal = np.array([got["goal"].point.x, got["goal"].point.y])
        field = Planner(FreeSpace.from_occupancy(blocked, 1.0), load_params()).field(goal)
        messages = field_messages(field, raster_key(blocked != 0))
        # the controller's status of episode 1 comes with its first decision, after the timeout
        assert lst.spin_until(lambda: "0" in lst.status and len(lst.forces) >= 20, 60)
        assert len(lst.ends()) == 0  # the episode is running
        for pub, m in zip(pubs, messages):
            pub.publish(m)
        assert lst.spin_until(lst.finished, 120), (tmp_path / "simulator.log").read_text()[-3000:]
        lst.spin_until(lambda: "1" in lst.status, 5.0)
        first, second = lst.status["0"], lst.status["1"]
        assert first["planner_source"] == "fallback" and first["planner_timeouts"] == "1"
        assert (second["planner_source"], second["planner_wait_s"]) == ("node", "0.000")
        log = (tmp_path / "controller.log").read_text()
        assert log.index("planning in-process") < log.index("planner field")  # the field came during episode 1
        assert [int(v["steps"]) for v in lst.ends()] == [2500, 2500] and sim.wait(timeout=30) == 0
    finally:
        _stop(ctl, sim)
        lst.close()


def test_an_unreachable_goal_runs_to_the_step_limit_on_the_planner_nodes_field(tmp_path, tiny_model):
    """A goal walled off: the planner node's field says UNREACHABLE where the flock is, and the DQN
    node behaves as in-process (sub-goal = the goal, distance inf) every decision until the step
    limit. The test plays the lockstep simulator (the scenarios have no such scene)."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PointStamped, WrenchStamped

    from herd_planner.geodesic import UNREACHABLE, Planner
    from herd_planner.params import load_params
    from herd_planner.roadmap import FreeSpace
    from herd_policy.controller import DQNController
    from herd_sim import messages as m
    from herd_sim import topics
    from herd_sim.control import observe
    from herd_sim.episode import EpisodeSpec, HerdSim
    from herd_sim.scenarios import Scene
    from herd_sim.world import World

    walls = (np.array([[150.0, 150.0], [250.0, 150.0], [250.0, 160.0], [150.0, 160.0]]),
             np.array([[150.0, 150.0], [160.0, 150.0], [160.0, 250.0], [150.0, 250.0]]))
    world = World(250.0, 250.0, walls, goal=np.array([205.0, 205.0]), goal_radius=20.0)
    base = make_episode("open", 3)
    episode = EpisodeSpec(Scene("walled", 0, world, base.scene.flock_start, base.scene.shepherd_start),
                          base.initial, base.behavior)
    cfg = SimConfig().replace(episode={"max_steps": 150})
    own = Planner(FreeSpace.from_occupancy(world.occupancy(1.0) != 0, 1.0), load_params()).field(world.goal)
    assert own.query_batch(base.initial.sheep_pos[0].mean(0)[None])[2][0] == UNREACHABLE

    env = dict(os.environ, ROS_DOMAIN_ID=str(next(_DOMAINS)))
    lst = Listener(env)
    n = lst.node
    pub_map = n.create_publisher(type(m.occupancy_grid(world, Time())), topics.MAP, topics.latched())
    pub_goal = n.create_publisher(PointStamped, topics.GOAL, topics.latched())
    pub_ep = n.create_publisher(type(m.episode_status({})), topics.EPISODE, topics.events())
    pub_state = n.create_publisher(type(m.sheep_state_cloud(np.zeros((1, 2)), np.zeros((1, 2)), Time())),
                                   topics.SHEEP_STATE, topics.stream())
    pub_odom = n.create_publisher(type(m.shepherd_odometry(np.zeros(2), np.zeros(2), Time())), topics.SHEPHERD_ODOM,
                                  topics.stream())
    answers, subgoals = {}, {}
    n.create_subscription(WrenchStamped, topics.FORCE, lambda w: answers.setdefault(m.time_ns(w.header.stamp), w),
                          topics.stream())
    n.create_subscription(PointStamped, topics.SUBGOAL, lambda p: subgoals.setdefault(m.time_ns(p.header.stamp), p),
                          topics.stream())
    planner = ctl = None
    try:
        planner = _start([_exe("herd_planner", "planner")], tmp_path / "planner.log", env)
        ctl = _start([_exe("herd_sim", "controller"), "dqn", "--ros-args", "-p", f"model:={tiny_model}"],
                     tmp_path / "controller.log", env)
        assert lst.spin_until(lambda: pub_state.get_subscription_count() > 0 and pub_odom.get_subscription_count() > 0
                              and pub_map.get_subscription_count() >= 2 and n.count_publishers(topics.FORCE) > 0
                              and n.count_publishers(topics.PLANNER_FIELD_INFO) > 0, 60)
        stamp0 = m.sim_time(0, cfg.world.dt)
        pub_map.publish(m.occupancy_grid(world, stamp0))
        pub_goal.publish(m.point_stamped(world.goal, stamp0))
        pub_ep.publish(m.episode_status({"scenario": "walled", "seed": 0, "episode": 0, "status": "running",
                                         "goal_radius": world.goal_radius, "dt": cfg.world.dt,
                                         "frame_skip": cfg.episode.frame_skip}))
        sim = HerdSim([episode], cfg)
        ref = DQNController(str(tiny_model))
        ref.reset(world, cfg, 0)
        k = 0
        while not sim.done[0]:  # lockstep to the step limit
            s = sim.state
            stamp = m.sim_time(int(sim.steps[0]), cfg.world.dt)
            ns = m.time_ns(stamp)
            expected = ref.act(observe(sim, 0))
            deadline = time.monotonic() + (15.0 if k == 0 else 5.0)
            while ns not in answers and time.monotonic() < deadline:  # re-send like the simulator
                pub_state.publish(m.sheep_state_cloud(s.sheep_pos[0], s.sheep_vel[0], stamp))
                pub_odom.publish(m.shepherd_odometry(s.shepherd_pos[0], s.shepherd_vel[0], stamp))
                lst.spin_until(lambda: ns in answers, 0.5)
            assert ns in answers, f"no answer to decision {k}: the controller hangs"
            w = answers[ns].wrench.force
            assert np.array_equal([w.x, w.y], expected), k
            assert lst.spin_until(lambda: ns in subgoals, 2.0)
            assert [subgoals[ns].point.x, subgoals[ns].point.y] == list(world.goal)  # goal: unreachable
            assert ref.last_geodesic == float("inf")
            sim.step(np.array([[w.x, w.y]]))
            k += 1
        assert k == 30 and sim.results()[0].status == "timeout"
        assert lst.spin_until(lambda: "0" in lst.status, 2.0) and lst.status["0"]["planner_source"] == "node"
    finally:
        _stop(ctl, planner)
        lst.close()
