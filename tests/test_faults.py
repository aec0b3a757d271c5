"""Fault injection over DDS (issue 25, part 2): real processes, one fault per test.

Each test starts the stack (or the part of it the fault needs) as separate processes, exactly as
a user does, injects one fault at a moment drawn from a seeded RNG (so a run is repeatable as far
as DDS timing allows), and checks the documented outcome (docs/reliability.md, "Injected
faults"): bring-up status and message, the episode's status and lockstep counts, a bag that
opens (or is recovered by ``bag_recover``) holding every message up to the fault, no traceback,
no process left behind. Every wait is bounded; a failing test prints every process's log (the
fixture prints them at teardown; pytest shows them for failures only).

Covered elsewhere and not repeated here: controller SIGKILL -> ``controller_lost``
(tests/test_stack_e2e.py), planner SIGKILL mid-episode (tests/test_stack_planner.py), recorder
SIGKILL -> a recoverable bag (src/herd_sim/test/test_bag_ros.py).

Domains 217-229: tests/test_stack_planner.py draws 210-216 of its 210-229, test_bag_report.py
takes 230, the others lie below 210.
"""

from __future__ import annotations

import copy
import itertools
import json
import os
import re
import resource
import signal
import subprocess
import sys
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

from herd_sim.soak import running, start_time

# Every wait in a test is bounded; this is the backstop for the whole test (fixtures included).
pytestmark = [pytest.mark.ros, pytest.mark.timeout(180)]

_DOMAINS = itertools.cycle(range(217, 230))
DT_NS = 50_000_000  # one simulation step (dt = 0.05 s) in ns
FRAME = 5           # steps per decision (frame_skip)


def _rng(name: str) -> np.random.Generator:
    """The seeded RNG of one test (the 'random moment' of its fault)."""
    return np.random.default_rng(zlib.crc32(name.encode()))


def _exe(pkg, name):
    from ament_index_python.packages import get_package_prefix

    return str(Path(get_package_prefix(pkg)) / "lib" / pkg / name)


# (a pid's start time tells it from a reused one: herd_sim.soak's helpers)


class Harness:
    """The processes one test starts (and those the bring-up starts for it), their logs, and the
    check that none is left behind."""

    def __init__(self, directory: Path):
        self.dir = directory
        self.domain = next(_DOMAINS)
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain), PYTHONUNBUFFERED="1")
        self.procs: dict[str, subprocess.Popen] = {}
        self.pids: dict[str, tuple[int, str | None]] = {}
        self.logs: dict[str, Path] = {}

    def start(self, name: str, argv: list[str], **popen) -> subprocess.Popen:
        log = self.dir / f"{name}.log"
        with open(log, "w") as f:
            proc = subprocess.Popen(argv, stdout=f, stderr=subprocess.STDOUT, env=self.env,
                                    start_new_session=True, **popen)
        self.procs[name], self.logs[name] = proc, log
        self.pids[name] = (proc.pid, start_time(proc.pid))
        return proc

    def bringup(self, out: Path, *args, **popen) -> subprocess.Popen:
        return self.start("bringup", [sys.executable, "-m", "herd_sim.bringup", "--out", str(out), "--domain-id",
                                      str(self.domain), *args], **popen)

    def adopt(self, out: Path, expected: set[str], timeout: float = 30.0) -> dict[str, int]:
        """The bring-up's children (its ``pids.json``, once it names ``expected``), watched too."""
        deadline = time.monotonic() + timeout
        pids: dict[str, int] = {}
        while time.monotonic() < deadline:
            try:
                pids = json.loads((out / "pids.json").read_text())
            except (OSError, ValueError):
                pids = {}
            if expected <= set(pids):
                break
            time.sleep(0.05)
        assert expected <= set(pids), f"the bring-up started {sorted(pids)}, not {sorted(expected)}"
        for name, pid in pids.items():
            self.pids.setdefault(name, (pid, start_time(pid)))
            self.logs.setdefault(name, out / f"{name}.log")
        return pids

    def log(self, name: str) -> str:
        path = self.logs.get(name)
        return path.read_text(errors="replace") if path is not None and path.exists() else ""

    def alive(self) -> list[str]:
        return [f"{n} (pid {pid})" for n, (pid, started) in self.pids.items() if running(pid, started)]

    def wait_gone(self, timeout: float = 10.0) -> list[str]:
        """Reap the test's own children; the names of processes still running after ``timeout``."""
        deadline = time.monotonic() + timeout
        while True:
            for p in self.procs.values():
                p.poll()
            left = self.alive()
            if not left or time.monotonic() > deadline:
                return left
            time.sleep(0.05)

    def tracebacks(self) -> list[str]:
        return [n for n in self.logs if "Traceback (most recent call last)" in self.log(n)]

    def print_logs(self) -> None:
        for name in self.logs:
            print(f"===== {name} ({self.logs[name]}) =====\n{self.log(name)[-6000:]}")

    def kill_all(self) -> None:
        """SIGKILL whatever is left of what this test started (by pid, never by name)."""
        for name, (pid, started) in self.pids.items():
            if running(pid, started):
                try:
                    os.killpg(pid, signal.SIGKILL) if name in self.procs else os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        for p in self.procs.values():
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass


@pytest.fixture
def harness(tmp_path):
    h = Harness(tmp_path)
    yield h
    h.print_logs()  # pytest shows a test's captured output only when it fails
    left = h.wait_gone(timeout=2.0)
    h.kill_all()
    assert not left, f"processes left behind: {left}"


def _deep_stream():
    """``topics.stream()`` (reliable, volatile) with a deep queue: the test's executor takes one
    message per wake-up and must miss none of ~100 decisions a second."""
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=1000, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)


class Listener:
    """The test's window on the graph: episode messages, answers (force stamps) seen."""

    def __init__(self, domain: int, name: str = "fault_listener"):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticStatus
        from geometry_msgs.msg import WrenchStamped
        from rclpy.executors import SingleThreadedExecutor

        from herd_sim import messages as m
        from herd_sim import topics

        self.rclpy, self.m, self.topics = rclpy, m, topics
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node(name, namespace=topics.NAMESPACE, context=self.ctx)
        self.episodes: list[tuple[float, dict]] = []  # (arrival, values)
        self.forces: set[int] = set()
        self.node.create_subscription(DiagnosticStatus, topics.EPISODE,
                                      lambda msg: self.episodes.append((time.monotonic(), m.status_values(msg))),
                                      topics.events())
        self.node.create_subscription(WrenchStamped, topics.FORCE, self._on_force, _deep_stream())
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def _on_force(self, msg):
        self.forces.add(self.m.time_ns(msg.header.stamp))

    def decision(self) -> int:
        """The newest decision answered (the first episode's: its stamp / 5 steps), -1 before any."""
        return max(self.forces, default=-FRAME * DT_NS) // (FRAME * DT_NS)

    def ends(self) -> list[dict]:
        return [v for _, v in self.episodes if v.get("status") not in ("running", "finished")]

    def finished(self) -> bool:
        return any(v.get("status") == "finished" for _, v in self.episodes)

    def spin_until(self, cond, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not cond():
            self.ex.spin_once(timeout_sec=0.02)
        return cond()

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


def _bag_stamps(bag: Path) -> tuple[list[int], set[int]]:
    """The distinct ``sheep/state`` stamps (sorted) and the ``shepherd/force`` stamps of a bag."""
    from herd_sim.bag.reader import iter_messages
    from herd_sim.messages import time_ns

    states, forces = set(), set()
    for topic, msg, _, _ in iter_messages(bag, ["/herd/sheep/state", "/herd/shepherd/force"]):
        (states if topic == "/herd/sheep/state" else forces).add(time_ns(msg.header.stamp))
    return sorted(states), forces


def _assert_every_decision_up_to_the_fault(bag: Path, seen: set[int], unanswered: int = 1,
                                           unasked: int = 0) -> tuple[int, int]:
    """The bag holds the episode's states without a gap from its first, the answers to them
    without a gap (from the first state or the second: a first answer can be lost to discovery,
    before the controller's writer has matched the simulator), all but the last ``unanswered``
    states answered (``unasked``: the answers may run that many ahead of the states), and every
    answer the listener saw before the fault; returns (states, answers)."""
    d = FRAME * DT_NS
    states, forces = _bag_stamps(bag)
    assert states, f"no states in {bag}"
    assert states == [k * d for k in range(len(states))], "the bag misses states"
    assert forces, f"no answers in {bag}"
    first, last = min(forces) // d, max(forces) // d
    assert sorted(forces) == [k * d for k in range(first, last + 1)] and first <= 1, "the bag misses answers"
    assert -unasked <= len(states) - 1 - last <= unanswered, (len(states), first, last)
    assert seen <= forces, f"answers seen before the fault but not in the bag: {sorted(seen - forces)[:5]}"
    return len(states), len(forces)


# -- a signal to one process of the stack, mid-episode (through the bring-up) --------------------
# Fear 0: the sheep ignore the shepherd, so the episode cannot end before the fault.
STACK = ["--controller", "simple", "--scenario", "filter-0", "--seed", "0", "--max-steps", "100000", "--fear", "0"]

SIGNAL_FAULTS = {
    # process, signal: bring-up exit status, what it says
    ("controller", "SIGINT"): (4, "a process died: controller (exit 0)"),
    ("planner", "SIGINT"): (4, "a process died: planner (exit 0)"),
    ("record", "SIGINT"): (4, "a process died: record (exit 0)"),
    ("simulator", "SIGINT"): (5, "the simulator exited (exit 0) after 0 of 1 episode(s)"),
    ("simulator", "SIGKILL"): (4, "simulator exited with -9"),
}


@pytest.mark.parametrize("process,sig", list(SIGNAL_FAULTS), ids=[f"{p}-{s}" for p, s in SIGNAL_FAULTS])
def test_a_signal_to_a_process_mid_episode_stops_the_run_with_a_complete_bag(harness, process, sig):
    h = harness
    decisions = int(_rng(f"{process}-{sig}").integers(10, 120))  # the moment: once this decision is answered
    out, bag = h.dir / "out", h.dir / "run.mcap"
    expected = {"record", "controller", "simulator"} | ({"planner"} if process == "planner" else set())
    lst = Listener(h.domain)  # before the stack: the listener is matched by the time it runs
    try:
        run = h.bringup(out, *STACK, "--record", str(bag), *([] if process == "planner" else ["--no-planner"]))
        assert lst.spin_until(lambda: lst.decision() >= decisions or run.poll() is not None, 90.0), \
            f"no answer to decision {decisions} within 90 s"
        assert run.poll() is None and not lst.ends(), "the episode ended before the fault"
        pids = h.adopt(out, expected)
        seen = set(lst.forces)
        os.kill(pids[process], getattr(signal, sig))
        t0 = time.monotonic()
        rc = run.wait(timeout=60)
        stopped_s = time.monotonic() - t0
    finally:
        lst.close()
    text = h.log("bringup")
    code, message = SIGNAL_FAULTS[process, sig]
    assert rc == code and message in text, text
    assert stopped_s < 15.0, f"the bring-up took {stopped_s:.1f} s to stop"
    assert h.wait_gone() == []  # no orphan: every process of the stack is gone
    summary = json.loads((out / "summary.json").read_text())
    assert summary["episodes"] == []  # the episode never ended: no row, no made-up status
    # The recorder finished its bag (SIGINT from the fault or from the bring-up's stop): complete,
    # with every decision up to the fault.
    from herd_sim.bag.reader import open_bag
    from herd_sim.bag.report import report_bag

    index = open_bag(bag)
    assert index.rosbag2_metadata["message_count"] == index.message_count
    # A controller that is gone answers no more: the simulator holds its last command for the
    # states it publishes until the bring-up stops it (one each decision_timeout_s, 2 s).
    n_states, n_answers = _assert_every_decision_up_to_the_fault(bag, seen, 3 if process == "controller" else 1)
    # The bag's own report: the episode up to the fault, no summary to agree with. It reads the
    # sheep PoseArray, published after sheep/state: the recorder may be stopped between the two.
    (ep,) = report_bag(bag).episodes
    assert ep.steps in ((n_states - 1) * FRAME, (n_states - 2) * FRAME) and ep.agrees is None
    assert re.search(r"record: wrote \d+ messages", h.log("record")), h.log("record")
    if process == "planner":
        assert {"/herd/planner/field", "/herd/planner/field/info"} <= set(index.topics)
    assert h.tracebacks() == []
    print(f"MEASURED {process} {sig}: signal after decision {max(seen) // (FRAME * DT_NS)} ({decisions} drawn; "
          f"{len(seen)} answers seen), bag "
          f"{n_states} states, {n_answers} answers, bring-up stopped {stopped_s:.2f} s after the signal")


# -- a controller stopped with SIGINT, at the process level: the simulator's own outcome ----------
def test_a_controller_stopped_with_sigint_mid_episode_ends_it_as_controller_lost(harness):
    h = harness
    decisions = int(_rng("controller-SIGINT-lockstep").integers(10, 120))  # once this decision is answered
    lst = Listener(h.domain)
    try:
        ctl = h.start("controller", [_exe("herd_baselines", "simple_rule"), "--ros-args", "-p", "planner:=inprocess"])
        sim = h.start("simulator", [_exe("herd_sim", "simulator"), "--ros-args", "-p", "scenario:=fences-4-fixed",
                                    "-p", "seed:=1", "-p", "max_steps:=100000", "-p", "controller_loss_s:=1.0",
                                    "-p", "decision_timeout_s:=0.3"])
        assert lst.spin_until(lambda: lst.decision() >= decisions and lst.episodes, 90.0), \
            f"no answer to decision {decisions} within 90 s"
        assert not lst.ends()
        ctl.send_signal(signal.SIGINT)
        t0 = time.monotonic()
        assert ctl.wait(timeout=15) == 0  # a clean exit
        assert lst.spin_until(lst.finished, 30.0), "no end of the episode within 30 s"
        assert sim.wait(timeout=30) == 0  # the simulator finished its run instead of hanging
    finally:
        lst.close()
    (end,) = lst.ends()
    detected_s = next(t for t, v in lst.episodes if v.get("status") == "controller_lost") - t0
    assert end["status"] == "controller_lost"
    assert int(end["steps"]) >= FRAME * (decisions - 1)
    # After the last answer the command is held for one decision each decision_timeout_s (0.3 s)
    # until the loss (1.0 s): 2 or 3 (more when the rule's first decision, which builds its
    # roadmap, took longer than 0.3 s: held too, its late answer refused).
    assert int(end["missed_decisions"]) >= 2, end
    assert 0.9 < detected_s < 10.0, detected_s
    assert h.tracebacks() == [] and h.wait_gone() == []
    print(f"MEASURED controller SIGINT: controller_lost {detected_s:.2f} s after the signal "
          f"(controller_loss_s 1.0), {end['missed_decisions']} decisions held, {end['refused_answers']} refused, "
          f"at step {end['steps']}")


# -- answers with wrong stamps: a controller played by the test --------------------------------
class Rogue:
    """A controller node in the test process: answers each new state as ``decide`` says.

    ``decide(stamp_ns)`` returns ``[(delay_s, stamp_ns, (fx, fy)), ...]``: what to publish, when
    (``delay_s`` None: just before the answers to the next new state, i.e. once the simulator has
    given up waiting and moved on).
    Records the states (sheep and shepherd positions, by stamp), every answer seen on the force
    topic (its own carry ``torque.z = 1``) and the episode messages."""

    def __init__(self, domain: int, decide, answer_resends=lambda ns: False):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticStatus
        from geometry_msgs.msg import WrenchStamped
        from nav_msgs.msg import Odometry
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import PointCloud2

        from herd_sim import messages as m
        from herd_sim import topics

        self.rclpy, self.m, self.WrenchStamped = rclpy, m, WrenchStamped
        self.decide, self.answer_resends = decide, answer_resends
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("rogue_controller", namespace=topics.NAMESPACE, context=self.ctx)
        self.pub = self.node.create_publisher(WrenchStamped, topics.FORCE, topics.stream())
        self.sheep: dict[int, np.ndarray] = {}
        self.shepherd: dict[int, np.ndarray] = {}
        self.answers: dict[int, list[tuple[bool, tuple[float, float]]]] = {}  # stamp: [(mine, force)]
        self.sent: list[tuple[int, tuple[float, float]]] = []
        self.episodes: list[dict] = []
        self.due: list[tuple[float, int, tuple[float, float]]] = []
        deep = _deep_stream()
        self.node.create_subscription(PointCloud2, topics.SHEEP_STATE, self._on_state, deep)
        self.node.create_subscription(Odometry, topics.SHEPHERD_ODOM, self._on_odom, deep)
        self.force_sub = self.node.create_subscription(WrenchStamped, topics.FORCE, self._on_force, deep)
        self.node.create_subscription(DiagnosticStatus, topics.EPISODE,
                                      lambda msg: self.episodes.append(m.status_values(msg)), topics.events())
        self.ex = SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)

    def _on_state(self, msg):
        ns = self.m.time_ns(msg.header.stamp)
        if ns in self.sheep:
            if self.answer_resends(ns):
                self.due += [(0.0, stamp, force) for delay, stamp, force in self.decide(ns)]
                self._publish_due()
            return  # a re-send: answered (or not) once
        self.sheep[ns] = self.m.sheep_from_cloud(msg)[0]
        now = time.monotonic()
        self.due = [(now if t is None else t, stamp, force) for t, stamp, force in self.due]
        self._publish_due()
        for delay, stamp, force in self.decide(ns):
            self.due.append((None if delay is None else now + delay, stamp, force))
        self._publish_due()

    def _on_odom(self, msg):
        p = msg.pose.pose.position
        self.shepherd.setdefault(self.m.time_ns(msg.header.stamp), np.array([p.x, p.y]))

    def _on_force(self, msg):
        w = msg.wrench
        self.answers.setdefault(self.m.time_ns(msg.header.stamp), []).append(
            (w.torque.z == 1.0, (w.force.x, w.force.y)))

    def _publish_due(self):
        now = time.monotonic()
        ready = [d for d in self.due if d[0] is not None and d[0] <= now]
        self.due = [d for d in self.due if d[0] is None or d[0] > now]
        for _, stamp, force in ready:
            out = self.WrenchStamped()
            out.header.stamp = self.m.sim_time(stamp // DT_NS, DT_NS * 1e-9)
            out.wrench.force.x, out.wrench.force.y = float(force[0]), float(force[1])
            out.wrench.torque.z = 1.0  # the rogue's mark (the simulator reads force.x/y only)
            self.pub.publish(out)
            self.sent.append((stamp, force))

    def finished(self) -> bool:
        return any(v.get("status") == "finished" for v in self.episodes)

    def ends(self) -> list[dict]:
        return [v for v in self.episodes if v.get("status") not in ("running", "finished")]

    def spin_until(self, cond, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not cond():
            self.ex.spin_once(timeout_sec=0.01)
            self._publish_due()
        return cond()

    def close(self):
        self.ex.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.ctx)


def _sim_cfg(max_steps: int, fear: float | None):
    """The simulator node's config for ``max_steps:=`` and ``fear:=`` (sim_node.py)."""
    from herd_sim.params import SimConfig

    cfg = SimConfig().replace(episode={"max_steps": max_steps})
    if fear is not None:
        cfg = cfg.replace(sheep={"fear": float(fear)}, randomization={"fear": None})
    return cfg


def _assert_summary_is(end: dict, result) -> None:
    assert (end["status"], int(end["steps"])) == (result.status, result.steps)
    assert float(end["shepherd_path_m"]) == pytest.approx(result.shepherd_path_m, abs=1e-6)
    assert float(end["flock_path_m"]) == pytest.approx(result.flock_path_m, abs=1e-6)


KINDS = ("past", "future", "out_of_order", "twice", "late")
"""One episode each: an answer stamped with the previous state's stamp before the right one; with
the next state's stamp before the right one; the right answer followed by a stale one (the
previous state's); the right answer twice (the second with another force); the right answer
late, after the decision timeout (once the next state is out: the simulator held the last
command)."""
ROGUE_STEPS = 250         # every episode runs to this step limit (fear 0): 50 decisions
WARM_UP = 1               # episodes without a fault first: discovery settles (see rogue_run)
ROGUE_SEED = 3
DECISION_TIMEOUT_S = 0.8
WILD = (-1000.0, 1000.0)  # a wrong answer's force: any decision that took one shows in the path


def _rogue_plan():
    rng = _rng("rogue-answers")
    n = ROGUE_STEPS // FRAME
    forces = rng.uniform(-15.0, 15.0, size=(len(KINDS), n, 2))
    # faulty decisions: never the first two or the last five, three apart (independent faults)
    faulty = [set(int(d) for d in rng.choice(np.arange(2, n - 5, 3), size=3 if k == "late" else 4, replace=False))
              for k in KINDS]
    return forces, faulty


@pytest.fixture(scope="module")
def rogue_run(tmp_path_factory):
    """One simulator run of WARM_UP + len(KINDS) episodes, the test playing the controller:
    episode WARM_UP + k carries fault KINDS[k] at the decisions ``faulty[k]``. In the warm-up
    episode the test also answers re-sent states: its first answers may be lost while its
    writer has not matched the simulator's reader yet (discovery is asymmetric)."""
    h = Harness(tmp_path_factory.mktemp("rogue"))
    forces, faulty = _rogue_plan()
    d_ns = FRAME * DT_NS

    def decide(ns):
        e, local = divmod(ns // DT_NS, ROGUE_STEPS + 1)  # episode e starts at step e * (steps + 1)
        if local >= ROGUE_STEPS:
            # An episode's final state asks for no answer, but a controller cannot know that it
            # is the final one and answers it (in the next episode): ignored, never counted.
            return [(0.0, ns, WILD)]
        d = local // FRAME
        e -= WARM_UP
        if e < 0:
            return [(0.0, ns, (0.0, 0.0))]
        right = (0.0, ns, tuple(forces[e, d]))
        if d not in faulty[e]:
            return [right]
        return {"past": [(0.0, ns - d_ns, WILD), right],
                "future": [(0.0, ns + d_ns, WILD), right],
                "out_of_order": [right, (0.0, ns - d_ns, WILD)],
                "twice": [right, (0.0, ns, WILD)],
                "late": [(None, ns, tuple(forces[e, d]))]}[KINDS[e]]

    rogue = Rogue(h.domain, decide, answer_resends=lambda ns: ns // DT_NS < WARM_UP * (ROGUE_STEPS + 1))
    try:
        sim = h.start("simulator", [_exe("herd_sim", "simulator"), "--ros-args", "-p", "scenario:=open",
                                    "-p", f"seed:={ROGUE_SEED}", "-p", f"episodes:={WARM_UP + len(KINDS)}",
                                    "-p", f"max_steps:={ROGUE_STEPS}", "-p", "fear:=0.0",
                                    "-p", f"decision_timeout_s:={DECISION_TIMEOUT_S}", "-p", "resend_s:=0.2",
                                    "-p", "controller_loss_s:=5.0"])
        t0 = time.monotonic()
        done = rogue.spin_until(rogue.finished, 120.0)
        wall = time.monotonic() - t0
        code = sim.wait(timeout=30) if done else None
    finally:
        rogue.close()
    try:
        assert done, "the simulator did not finish its episodes within 120 s"
        assert code == 0 and h.tracebacks() == [] and h.wait_gone() == []
        ends = rogue.ends()
        assert [int(v["episode"]) for v in ends] == list(range(WARM_UP + len(KINDS)))
        yield {"ends": ends[WARM_UP:], "forces": forces, "faulty": faulty, "wall": wall, "harness": h}
    finally:
        h.print_logs()
        h.kill_all()


@pytest.mark.parametrize("kind", KINDS)
def test_an_answer_with_a_wrong_stamp_is_refused_counted_and_never_applied(rogue_run, kind):
    """Only the first answer stamped with the pending state's stamp counts: the episode equals the
    in-process run with the right answers (a late one: the last command held), and each wrong
    answer is refused and counted in the episode's summary."""
    from herd_sim.episode import HerdSim, make_episode

    rogue_run["harness"].print_logs()  # shown if this test fails
    e = KINDS.index(kind)
    end, faulty, forces = rogue_run["ends"][e], rogue_run["faulty"][e], rogue_run["forces"][e]
    cfg = _sim_cfg(ROGUE_STEPS, 0.0)
    sim = HerdSim([make_episode("open", ROGUE_SEED + WARM_UP + e, cfg)], cfg)
    held = np.zeros(2)
    for d in range(ROGUE_STEPS // FRAME):
        if kind == "late" and d in faulty:
            force = held  # the simulator holds the last command for the late decision
        else:
            force = held = forces[d]
        sim.step(force.reshape(1, 2))
    result = sim.results()[0]
    assert result.status == "timeout" and result.steps == ROGUE_STEPS
    _assert_summary_is(end, result)
    assert int(end["refused_answers"]) == len(faulty), end
    assert int(end["missed_decisions"]) == (len(faulty) if kind == "late" else 0), end
    if kind == "late":
        assert int(end["resent_states"]) >= len(faulty)  # the state was re-sent while it waited
    print(f"MEASURED {kind}: refused {end['refused_answers']}, missed {end['missed_decisions']}, "
          f"re-sent {end['resent_states']}; run of {WARM_UP + len(KINDS)} episodes {rogue_run['wall']:.1f} s")


# -- a second controller on the same force topic --------------------------------------------------
def test_a_second_controller_on_the_force_topic_never_makes_a_decision_count_twice(harness):
    """A rule node and a second controller (the test) answer the same states: the first answer to
    each state is applied, the other refused and counted; no decision is missed or applied
    twice. Each recorded transition is checked against both answers: exactly one made it."""
    from herd_sim.episode import HerdSim, make_episode

    h = harness
    steps, seed = 300, 5
    n = steps // FRAME
    d_ns = FRAME * DT_NS
    first_rogue, last_rogue = 5, n // 2  # the second controller answers these decisions (see below)
    rogue_force = (12.0, -9.0)

    def decide(ns):
        d = ns // d_ns
        # From decision 5 (both controllers' answers reach the simulator by then) to half of
        # the episode (its answers are in long before the last decision ends the run).
        # Only once the test's force publisher has discovered the simulator's subscription: an
        # answer published before the two matched never reaches the simulator, which then counts
        # fewer refused answers than the test sent (seen in CI: 23 for 25).
        if first_rogue <= d < last_rogue and ns % d_ns == 0 and rogue.pub.get_subscription_count() >= 2:
            return [(0.0, ns, rogue_force)]
        return []

    rogue = Rogue(h.domain, decide)
    try:
        ctl = h.start("controller", [_exe("herd_baselines", "simple_rule"), "--ros-args", "-p", "planner:=inprocess"])
        # The test must see every answer of the rule, its first included: the simulator starts
        # only once the test's force subscription has discovered the rule's publisher (besides
        # its own). Without this wait, a loaded machine let the rule answer decision 0 before
        # discovery reached the test (1 run in 4: "no answer to decision 0").
        assert rogue.spin_until(lambda: rogue.force_sub.get_publisher_count() >= 2, 60.0), \
            "the test did not discover the rule node's force publisher within 60 s"
        rogue.spin_until(lambda: False, 0.5)  # the matching settles on both sides
        # both matched before the first state: state subscribers 2 (the rule node and the test)
        sim = h.start("simulator", [_exe("herd_sim", "simulator"), "--ros-args", "-p", "scenario:=open",
                                    "-p", f"seed:={seed}", "-p", f"max_steps:={steps}", "-p", "min_subscribers:=2",
                                    "-p", "settle_s:=1.5"])
        assert rogue.spin_until(rogue.finished, 90.0), "the simulator did not finish within 90 s"
        assert sim.wait(timeout=30) == 0
        # the rule's last answers may reach the test after the simulator's last word
        (end,) = rogue.ends()
        last = (-(-int(end["steps"]) // FRAME) - 1) * FRAME * DT_NS  # the last decision's state
        rogue.spin_until(lambda: any(not mine for mine, _ in rogue.answers.get(last, [])), 5.0)
        ctl.send_signal(signal.SIGINT)
        assert ctl.wait(timeout=15) == 0
    finally:
        rogue.close()
    cfg = _sim_cfg(steps, None)
    ref = HerdSim([make_episode("open", seed, cfg)], cfg)
    stamps = sorted(rogue.sheep)
    # one state per decision (the last may end the episode within its 5 steps), and the final one
    assert len(stamps) == -(-int(end["steps"]) // FRAME) + 1
    wins = {"rule": 0, "second": 0}
    sent = dict(rogue.sent)
    for k, ns in enumerate(stamps[:-1]):
        nxt = stamps[k + 1]
        # (the rule node answers the newest state it holds: it skips one that the second
        # controller's answer moved past before the rule got to it)
        candidates = {"rule": f for mine, f in rogue.answers.get(ns, []) if not mine}
        if ns in sent:
            candidates["second"] = sent[ns]
        assert candidates, f"no answer to decision {k}"
        made = []
        for who, f in candidates.items():
            trial = copy.deepcopy(ref)
            trial.step(np.array([f]))
            if (np.array_equal(trial.state.sheep_pos[0], rogue.sheep[nxt])
                    and np.array_equal(trial.state.shepherd_pos[0], rogue.shepherd[nxt])):
                made.append((who, trial))
        assert made, f"decision {k}: the next state follows from neither answer"
        who, ref = made[0]
        wins[who] += 1
    rogue_answers = len(rogue.sent)
    # (every decision of the window once the simulator was matched, which it is within a few)
    assert (last_rogue - first_rogue) // 2 <= rogue_answers <= last_rogue - first_rogue, rogue_answers
    rule_answers = sum(1 for ns in stamps[:-1] for mine, _ in rogue.answers.get(ns, []) if not mine)
    _assert_summary_is(end, ref.results()[0])
    assert int(end["missed_decisions"]) == 0
    # every answer but the one applied to each decision is refused and counted
    assert int(end["refused_answers"]) == rule_answers + rogue_answers - (len(stamps) - 1), end
    assert h.tracebacks() == []
    print(f"MEASURED second controller: {len(stamps) - 1} decisions, {rule_answers} answers of the rule, "
          f"{rogue_answers} of the second; refused {end['refused_answers']}; applied: {wins}")


# -- the disk fills while recording --------------------------------------------------------------
def test_a_full_disk_while_recording_stops_the_run_with_a_clear_error_and_a_recoverable_bag(harness):
    """The recorder runs under a file-size limit (RLIMIT_FSIZE, set on the running process: a
    write past it fails with EFBIG, as one on a full disk with ENOSPC): the bag reaches the
    limit mid-episode. The recorder stops with one clear error naming the messages the file
    keeps (no traceback), the bring-up stops the run, and ``bag_recover`` restores exactly
    those messages: every decision up to the last complete chunk."""
    from herd_sim.bag.errors import BagTruncatedError
    from herd_sim.bag.reader import open_bag, salvage

    h = harness
    cap = int(_rng("disk-full").integers(150, 260)) * 1024  # the bag's first chunks are ~55 kB + 0.5 kB a decision

    out, bag = h.dir / "out", h.dir / "run.mcap"
    run = h.bringup(out, *STACK, "--no-planner", "--record", str(bag))
    # The recorder, alone, gets the limit once it records (its DDS participant is up: Fast DDS
    # sizes files of its own at start-up), before the simulator starts.
    pid = h.adopt(out, {"record"})["record"]
    deadline = time.monotonic() + 60.0
    while "recording topics" not in h.log("record") and time.monotonic() < deadline and run.poll() is None:
        time.sleep(0.05)
    assert "recording topics" in h.log("record"), "the recorder did not start within 60 s"
    resource.prlimit(pid, resource.RLIMIT_FSIZE, (cap, cap))
    h.adopt(out, {"record", "controller", "simulator"}, timeout=90.0)
    rc = run.wait(timeout=120)
    text, record = h.log("bringup"), h.log("record")
    assert rc == 4 and "a process died: record (exit 1)" in text, text
    found = re.search(r"record: error: bag .* is incomplete \(no summary\) after a write error "
                      r"\(\[Errno 27\] File too large\): it holds the (\d+) messages of its complete chunks; "
                      r"bag_recover restores them", record)
    assert found, record
    kept = int(found.group(1))
    assert h.tracebacks() == [] and h.wait_gone() == []
    assert bag.stat().st_size <= cap
    with pytest.raises(BagTruncatedError):
        open_bag(bag)
    fixed = h.dir / "fixed.mcap"
    assert salvage(bag, fixed).messages == kept
    # Every topic's messages up to the last complete chunk: a chunk may end between a state and
    # its answer, or (the recorder takes the force topic's queue before sheep/state's) between
    # an answer and its state; on a loaded machine one take holds a few decisions of each topic,
    # so the answers may run up to 3 ahead (CI once: 2).
    n_states, n_forces = _assert_every_decision_up_to_the_fault(fixed, set(), unanswered=2, unasked=3)
    assert n_states >= 20  # the limit came mid-episode, not at the start
    print(f"MEASURED disk full: limit {cap} B, {kept} messages kept ({n_states} states, {n_forces} answers)")
