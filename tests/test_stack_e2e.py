"""The ROS 2 stack end to end: real processes over DDS, one ROS domain per test.

Each test starts the stack with the bring-up command (simulator + controller [+ recorder]) as
separate processes, exactly as a user does, and checks what comes out.
"""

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

_DOMAINS = iter(range(20, 60))  # other test files use 60-99 (bags), 100-119 (controller node), 120-209 (planner), 230


def bringup(tmp_path, *args, timeout=120):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "herd_sim.bringup", "--out", str(out), "--domain-id", str(next(_DOMAINS)), *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").exists() else None
    return proc, summary, out


def in_process(controller_factory, kind, seeds, max_steps):
    cfg = SimConfig().replace(episode={"max_steps": max_steps})
    results, _ = run_episodes([make_episode(kind, s, cfg) for s in seeds], controller_factory, cfg)
    return results


@pytest.mark.parametrize("controller", ["simple", "complex", "strombom"])
def test_each_rule_node_herds_an_open_episode_exactly_like_in_process(tmp_path, controller):
    from herd_sim.controllers import make_controller

    # with the planner node (the default) for two, in-process planning (--no-planner) for one
    planner = ["--no-planner"] if controller == "strombom" else []
    proc, summary, _ = bringup(tmp_path, "--controller", controller, "--scenario", "open", "--seed", "1",
                               "--max-steps", "1500", *planner)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (ep,) = summary["episodes"]
    assert ep["planner_source"] == ("inprocess" if planner else "node")
    (ref,) = in_process(lambda: make_controller(controller), "open", [1], 1500)
    assert ep["status"] == ref.status
    assert ep["status"] in ("success", "timeout")
    assert int(ep["steps"]) == ref.steps
    assert float(ep["shepherd_path_m"]) == pytest.approx(ref.shepherd_path_m, abs=1e-6)
    assert ep["status"] in proc.stdout


def test_the_dqn_node_matches_the_in_process_dqn(tmp_path, tiny_model):
    """Through the planner node (the default): the DQN node observes through the planner's field;
    the run equals the in-process one and the bag holds the field, bit for bit the in-process
    planner's (tests/test_stack_planner.py: the shipped model, a rule, the faults)."""
    from herd_planner.field_io import field_from_published
    from herd_planner.geodesic import Planner
    from herd_planner.params import load_params
    from herd_planner.roadmap import FreeSpace
    from herd_policy.controller import DQNController
    from herd_sim.bag.reader import iter_messages
    from herd_sim.messages import status_values
    from herd_sim.planning import FieldAssembler

    bag = tmp_path / "run.mcap"
    proc, summary, _ = bringup(tmp_path, "--controller", "dqn", "--model", str(tiny_model), "--scenario", "filter-1",
                               "--seed", "0", "--max-steps", "250", "--record", str(bag))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (ep,) = summary["episodes"]
    (ref,) = in_process(lambda: DQNController(str(tiny_model)), "filter-1", [0], 250)
    assert ep["status"] == ref.status
    assert int(ep["steps"]) == ref.steps
    assert float(ep["shepherd_path_m"]) == pytest.approx(ref.shepherd_path_m, abs=1e-6)
    assert summary["planner"] == "node"
    assert (ep["planner_source"], ep["planner_fallbacks"], ep["planner_timeouts"]) == ("node", "0", "0")
    assert " node " in proc.stdout  # the row says where the planning came from
    clouds = {"/herd/planner/field": "lattice", "/herd/planner/field/chain": "chain",
              "/herd/planner/field/explicit": "explicit"}
    field_topics = [*clouds, "/herd/planner/field/info"]
    assert set(field_topics) | {"/herd/subgoal", "/herd/controller/status"} <= {t for t, *_ in iter_messages(bag)}
    asm, published = FieldAssembler(), None
    for topic, msg, *_ in iter_messages(bag, field_topics):
        got = asm.add_cloud(clouds[topic], msg) if topic in clouds else asm.add_info(status_values(msg))
        published = got or published
    assert published.key == ep["planner_field"]
    world = make_episode("filter-1", 0).scene.world
    blocked = world.occupancy(1.0) != 0
    remote = field_from_published(published, FreeSpace.from_occupancy(blocked, 1.0))
    own = Planner(FreeSpace.from_occupancy(blocked, 1.0), load_params()).field(world.goal)
    pts = np.random.default_rng(0).uniform(0.0, 250.0, (3000, 2))
    assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(own.query_batch(pts), remote.query_batch(pts)))


def test_a_steering_model_in_the_dqn_node_matches_the_in_process_one(tmp_path, tiny_steering_model):
    """A model of steering-point actions (the complex rule's tracker executes its points, routing
    on the planner node's roadmap) runs in the same policy node, unchanged: the episode equals
    the in-process one."""
    from herd_policy.controller import DQNController

    proc, summary, _ = bringup(tmp_path, "--controller", "dqn", "--model", str(tiny_steering_model),
                               "--scenario", "filter-1", "--seed", "0", "--max-steps", "250")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (ep,) = summary["episodes"]
    ctl = DQNController(str(tiny_steering_model))
    (ref,) = in_process(lambda: ctl, "filter-1", [0], 250)
    assert ep["planner_source"] == "node" and ep["planner_fallbacks"] == "0"
    assert (ep["status"], int(ep["steps"])) == (ref.status, ref.steps)
    assert float(ep["shepherd_path_m"]) == pytest.approx(ref.shepherd_path_m, abs=1e-6)
    assert ctl.executor is not None and ctl.last_action is not None


def test_the_dqn_node_with_a_rule_fallback_matches_the_in_process_one(tmp_path, tiny_model):
    from herd_policy.controller import DQNController
    from herd_policy.fallback import DQNWithFallback

    bag = tmp_path / "run.mcap"
    proc, summary, _ = bringup(tmp_path, "--controller", "dqn", "--model", str(tiny_model), "--fallback", "simple",
                               "--scenario", "open", "--seed", "2", "--max-steps", "300", "--record", str(bag))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (ep,) = summary["episodes"]
    made = []
    (ref,) = in_process(lambda: made.append(DQNWithFallback(model=str(tiny_model))) or made[-1], "open", [2], 300)
    assert made[0].fallback_decisions > 0  # the untrained DQN leaves the flock: the rule acted
    # The node says who made each decision; the bag's last word is the in-process count.
    from herd_sim.bag.reader import iter_messages
    from herd_sim.messages import status_values

    modes = [(msg.message, status_values(msg)) for _, msg, _, _ in iter_messages(bag, ["/herd/policy/mode"])]
    assert modes and {mo for mo, _ in modes} <= {"dqn", "fallback"}
    # The bag holds the node's word from the first decision on: the bring-up started the
    # simulator only once the recorder had subscribed to policy/mode.
    assert int(modes[0][1]["dqn_decisions"]) + int(modes[0][1]["fallback_decisions"]) == 1
    assert int(modes[-1][1]["fallback_decisions"]) == made[0].fallback_decisions
    # (the node may also answer the episode's final state, a decision the simulator never applies)
    assert int(modes[-1][1]["dqn_decisions"]) - made[0].mode_counts["dqn"] in (0, 1)
    (alone,) = in_process(lambda: DQNController(str(tiny_model)), "open", [2], 300)
    assert alone.shepherd_path_m != pytest.approx(ref.shepherd_path_m, abs=1e-6)
    assert ep["status"] == ref.status
    assert int(ep["steps"]) == ref.steps
    assert float(ep["shepherd_path_m"]) == pytest.approx(ref.shepherd_path_m, abs=1e-6)


def test_the_policy_node_refuses_an_unknown_fallback_rule_or_a_missing_file(tmp_path, tiny_model):
    env = dict(os.environ, ROS_DOMAIN_ID=str(next(_DOMAINS)))
    p = subprocess.run([_exe("herd_policy", "policy"), "--ros-args", "-p", f"model:={tiny_model}", "-p",
                        "fallback:=wolf"], capture_output=True, text=True, timeout=60, env=env)
    assert p.returncode != 0
    assert "unknown controller 'wolf'" in p.stdout + p.stderr, p.stdout + p.stderr
    p = subprocess.run([_exe("herd_policy", "policy"), "--ros-args", "-p", f"model:={tiny_model}", "-p",
                        "fallback:=simple", "-p", f"fallback_params:={tmp_path / 'none.yaml'}"],
                       capture_output=True, text=True, timeout=60, env=env)
    assert p.returncode != 0 and "none.yaml" in p.stdout + p.stderr, p.stdout + p.stderr
    # A rule's node declares no fallback: it refuses the parameter at start-up, and the bring-up says so.
    proc, _, out = bringup(tmp_path, "--controller", "simple", "--fallback", "simple", timeout=90)
    assert proc.returncode == 4 and "a process died: controller" in proc.stderr, proc.stdout + proc.stderr
    assert "unknown parameter(s) ['fallback']" in (out / "controller.log").read_text()


def test_recording_the_run_gives_a_bag_whose_report_matches_the_summary(tmp_path):
    bag = tmp_path / "run.mcap"
    proc, summary, _ = bringup(tmp_path, "--controller", "simple", "--scenario", "open", "--seed", "4",
                               "--episodes", "2", "--max-steps", "800", "--record", str(bag))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    from herd_sim.bag.report import report_bag

    episodes = report_bag(bag).episodes
    assert all(e.agrees for e in episodes)
    assert [e.steps for e in episodes] == [int(v["steps"]) for v in summary["episodes"]]
    assert [e.success for e in episodes] == [v["status"] == "success" for v in summary["episodes"]]


def test_an_unknown_controller_or_bad_parameter_is_refused_with_a_reason(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "herd_sim.bringup", "--controller", "wolf"], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and "invalid choice" in proc.stderr
    from ament_index_python.packages import get_package_prefix

    sim = Path(get_package_prefix("herd_sim")) / "lib" / "herd_sim" / "simulator"
    env = dict(os.environ, ROS_DOMAIN_ID=str(next(_DOMAINS)))
    for bad, reason in [("scenario:=meadow", "unknown scenario"), ("episodes:=0", "episodes"),
                        ("mode:=fast", "mode")]:
        p = subprocess.run([str(sim), "--ros-args", "-p", bad], capture_output=True, text=True, timeout=60, env=env)
        assert p.returncode != 0, bad
        assert reason in (p.stdout + p.stderr), (bad, p.stdout + p.stderr)


def _start(argv, env):
    return subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                            start_new_session=True)


def _exe(pkg, name):
    from ament_index_python.packages import get_package_prefix

    return str(Path(get_package_prefix(pkg)) / "lib" / pkg / name)


def _episode_summaries(env, timeout):
    """Run an in-test listener for /herd/episode until 'finished'; returns the end-of-episode values."""
    import rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from diagnostic_msgs.msg import DiagnosticStatus

    from herd_sim.messages import status_values

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("listener", namespace="herd", context=ctx)
    got = []
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(DiagnosticStatus, "episode", lambda m: got.append(status_values(m)), qos)
    from geometry_msgs.msg import WrenchStamped

    forces = []  # answers seen: the controller is really running
    node.create_subscription(WrenchStamped, "shepherd/force", lambda m: forces.append(m), 10)
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline and not any(v.get("status") == "finished" for v in got):
            ex.spin_once(timeout_sec=0.05)
            yield got, len(forces)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_killing_the_controller_ends_the_episode_as_a_controller_loss(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(next(_DOMAINS)))
    # No planner node here: the rule plans in-process (it would first wait for a planner's field).
    ctl = _start([_exe("herd_baselines", "simple_rule"), "--ros-args", "-p", "planner:=inprocess"], env)
    # A scene the simple rule rarely finishes (fences-4-fixed: 0.06 in the paper), so the episode
    # is still running when the listener has seen 20 answers (an open-field episode can end in
    # ~2 s of lockstep, before the listener's first messages arrive).
    sim = _start([_exe("herd_sim", "simulator"), "--ros-args", "-p", "scenario:=fences-4-fixed", "-p", "seed:=1",
                  "-p", "max_steps:=100000", "-p", "controller_loss_s:=1.0", "-p", "decision_timeout_s:=0.3"], env)
    killed_at, answers_at_kill = None, 0
    started = time.monotonic()
    try:
        for got, answers in _episode_summaries(env, timeout=150):
            # Kill mid-episode, once the listener has matched both writers: it has seen the
            # simulator's "running" status (else the simulator may end the episode and exit before
            # discovery delivers its episode messages: CI saw exactly that) and 20 of the
            # controller's answers. Should discovery be that slow on a loaded machine, kill after
            # 30 s anyway; either way the simulator must detect the loss.
            if killed_at is None and ((got and answers >= 20) or time.monotonic() - started > 30.0):
                os.killpg(ctl.pid, signal.SIGKILL)
                killed_at, answers_at_kill = time.monotonic() - started, answers
        ends = [v for v in got if v.get("status") not in ("running", "finished")]
        seen = f"killed at {killed_at} s after {answers_at_kill} answers; episode messages {got}"
        assert [v["status"] for v in ends] == ["controller_lost"], seen + "\n" + _drain(sim)
        assert int(ends[0]["steps"]) > 0, seen
        assert sim.wait(timeout=30) == 0, _drain(sim)  # the simulator finished its run instead of hanging
    finally:
        for p in (ctl, sim):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)


def _drain(proc):
    """The process's output so far (it is killed first if still running), for a failure message."""
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGKILL)
    out, _ = proc.communicate(timeout=30)
    return out[-4000:]


def test_nan_forces_are_rejected_and_counted(tmp_path):
    """A controller that answers every state with NaN: the episode runs on, counting rejections."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import PointCloud2

    env = dict(os.environ, ROS_DOMAIN_ID=str(next(_DOMAINS)))
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("nan_controller", namespace="herd", context=ctx)
    pub = node.create_publisher(WrenchStamped, "shepherd/force", 10)

    def answer(msg):
        out = WrenchStamped()
        out.header.stamp = msg.header.stamp
        out.wrench.force.x = float("nan")
        pub.publish(out)

    node.create_subscription(PointCloud2, "sheep/state", answer, 10)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    from herd_sim.messages import status_values
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    # The episode reader exists before the simulator starts: the simulator's discovery of this
    # participant then brings both readers at once, so it cannot run its 20 decisions (it waits
    # for the state reader) and exit before it knows where its episode status goes.
    got = []
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(DiagnosticStatus, "episode", lambda m: got.append(status_values(m)), qos)
    sim = _start([_exe("herd_sim", "simulator"), "--ros-args", "-p", "scenario:=open", "-p", "max_steps:=100",
                  "-p", "min_subscribers:=1"], env)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not any(v.get("status") == "finished" for v in got):
            ex.spin_once(timeout_sec=0.05)
        (end,) = [v for v in got if v.get("status") == "timeout"]
        assert int(end["steps"]) == 100
        assert int(end["rejected_forces"]) == 20  # every decision's force was NaN
        assert int(end["missed_decisions"]) == 0
    finally:
        if sim.poll() is None:
            os.killpg(sim.pid, signal.SIGKILL)
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_interrupting_the_bringup_leaves_no_process_behind(tmp_path):
    out = tmp_path / "out"
    # Fear 0: the sheep ignore the shepherd, so the episode cannot end before the interrupt
    # (a solvable one ends in ~4 s on this machine).
    cmd = [sys.executable, "-m", "herd_sim.bringup", "--controller", "simple", "--scenario", "filter-0",
           "--max-steps", "100000", "--fear", "0", "--out", str(out), "--domain-id", str(next(_DOMAINS)),
           "--record", str(tmp_path / "run.mcap")]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (out / "simulator.log").exists():
        time.sleep(0.2)
    time.sleep(4.0)
    os.kill(proc.pid, signal.SIGINT)
    text, _ = proc.communicate(timeout=60)
    assert proc.returncode == 130, text
    assert "interrupted" in text
    pids = json.loads((out / "pids.json").read_text())
    assert set(pids) == {"record", "planner", "controller", "simulator"}
    alive = [name for name, pid in pids.items() if Path(f"/proc/{pid}").exists()
             and "zombie" not in Path(f"/proc/{pid}/status").read_text().lower()]
    assert alive == []
    # The recorder was stopped cleanly: its bag is complete and readable.
    from herd_sim.bag.reader import iter_messages

    assert sum(1 for _ in iter_messages(tmp_path / "run.mcap", topics=["/herd/map"])) >= 1


def test_the_state_mlp_node_matches_the_in_process_controller(tmp_path, tiny_state_clone):
    """The compact-state clone (state-mlp) in its node, on the planner node's roadmap: the episode
    equals the in-process one; a missing clone file stops the node with the file's name."""
    from herd_policy.state_policy import StateMLPController

    proc, summary, _ = bringup(tmp_path, "--controller", "state-mlp", "--model", str(tiny_state_clone),
                               "--scenario", "filter-1", "--seed", "0", "--max-steps", "250")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (ep,) = summary["episodes"]
    ctl = StateMLPController(model=str(tiny_state_clone))
    (ref,) = in_process(lambda: ctl, "filter-1", [0], 250)
    assert ep["planner_source"] == "node" and ep["missed_decisions"] == "0"
    assert (ep["status"], int(ep["steps"])) == (ref.status, ref.steps)
    assert float(ep["shepherd_path_m"]) == pytest.approx(ref.shepherd_path_m, abs=1e-6)
    assert ctl.label_changes > 0  # its choice moved with the state
    proc, _, out = bringup(tmp_path / "missing", "--controller", "state-mlp", "--model", str(tmp_path / "nope.pt"),
                           timeout=90)
    assert proc.returncode == 4 and "a process died: controller" in proc.stderr, proc.stdout + proc.stderr
    assert "model file not found" in (out / "controller.log").read_text()


def test_the_shipped_state_dqn_node_matches_the_in_process_controller(tmp_path):
    """The shipped learned shepherd (state-dqn, no --model: the shipped policy file) in its node,
    on the planner node's roadmap: the episode equals the in-process one."""
    from herd_policy.state_policy import StateDQNController

    proc, summary, _ = bringup(tmp_path, "--controller", "state-dqn", "--scenario", "filter-0", "--seed", "0",
                               "--max-steps", "300")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    (ep,) = summary["episodes"]
    ctl = StateDQNController()
    (ref,) = in_process(lambda: ctl, "filter-0", [0], 300)
    assert ep["planner_source"] == "node" and ep["missed_decisions"] == "0"
    assert (ep["status"], int(ep["steps"])) == (ref.status, ref.steps)
    assert float(ep["shepherd_path_m"]) == pytest.approx(ref.shepherd_path_m, abs=1e-6)
