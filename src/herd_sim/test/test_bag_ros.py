"""Recorder and player over real DDS: in-process nodes and recorder subprocesses.

Each test uses its own ROS domain id (rclpy.init(domain_id=...), ROS_DOMAIN_ID for
subprocesses) and waits with spin-until-condition deadlines, never fixed sleeps.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
import rclpy
from geometry_msgs.msg import Pose, PoseArray, PoseStamped, PointStamped
from nav_msgs.msg import OccupancyGrid
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from std_srvs.srv import Trigger

from herd_sim.bag import (BagNotFoundError, BagTruncatedError, BagWriteError, BagWriter,
                          QosRecord, iter_messages, open_bag, read_info, salvage)
from herd_sim.bag.info_cli import recover_main
from herd_sim.bag.player_node import Player
from herd_sim.bag.recorder_node import Recorder, select_topics
from herd_sim.bag.testing import next_domain_id, spin_until, wait_until

pytestmark = pytest.mark.ros

LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
LATCHED = QosRecord(history="keep_last", depth=1, durability="transient_local")
# A transient-local reader that keeps a burst (a depth-1 reader keeps only the newest sample).
LATCHED_DEEP = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)


@pytest.fixture
def ros():
    ctx = rclpy.Context()
    domain = next_domain_id()
    rclpy.init(context=ctx, domain_id=domain)
    executor = SingleThreadedExecutor(context=ctx)
    nodes = []

    def add(node):
        nodes.append(node)
        executor.add_node(node)
        return node

    def node(name, **kwargs):
        return add(rclpy.create_node(name, context=ctx, **kwargs))

    yield SimpleNamespace(ctx=ctx, domain=domain, executor=executor, add=add, node=node,
                          spin_until=lambda cond, timeout=10.0: spin_until(executor, cond,
                                                                           timeout))
    for n in reversed(nodes):
        if isinstance(n, Player):
            n.stop()
        if isinstance(n, Recorder):
            n.close()
        executor.remove_node(n)
        n.destroy_node()
    executor.shutdown()
    rclpy.try_shutdown(context=ctx)


def _recorder(ros, output, **params):
    defaults = dict(output=str(output), discovery_period=0.05, flush_interval=0.1)
    defaults.update(params)
    return ros.add(Recorder(context=ros.ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in defaults.items()]))


def _matched(subscriptions, publishers=()):
    """Both ends of every connection have discovered each other (DDS matching is asymmetric:
    a publisher can see its subscriber before the subscriber accepts the publisher's data)."""
    return (all(s.get_publisher_count() >= 1 for s in subscriptions)
            and all(p.get_subscription_count() >= 1 for p in publishers))


def _player(ros, **params):
    defaults = dict(start_paused=True)
    defaults.update(params)
    return ros.add(Player(context=ros.ctx, parameter_overrides=[
        Parameter(k, value=v) for k, v in defaults.items()]))


def _grid(value):
    grid = OccupancyGrid()
    grid.header.frame_id = "world"
    grid.info.width, grid.info.height, grid.info.resolution = 3, 2, 0.5
    grid.data = [value, 0, -1, 100, value, 1]
    return grid


def _sheep(i):
    msg = PoseArray()
    msg.header.frame_id = "world"
    msg.header.stamp.sec = i
    msg.poses = [Pose() for _ in range(i % 4)]
    for k, pose in enumerate(msg.poses):
        pose.position.x, pose.position.y = float(i), float(k)
    return msg


def _shepherd(i):
    msg = PoseStamped()
    msg.header.frame_id = "world"
    msg.pose.position.x = 2.0 * i
    return msg


def test_select_topics_rules():
    graph = [("/herd/sheep", ["geometry_msgs/msg/PoseArray"]), ("/clock", ["c"]),
             ("/herd/plan/_service_event", ["s"]), ("/herdsman", ["x"]), ("/other", ["x"]),
             ("/herd/nav/_action/feedback", ["f"])]
    assert [n for n, _ in select_topics(graph, (), "/herd", True)] == ["/herd/sheep", "/clock"]
    assert [n for n, _ in select_topics(graph, (), "/herd", False)] == ["/herd/sheep"]
    assert [n for n, _ in select_topics(graph, ("/other",), "/herd", True)] == ["/other"]
    assert len(select_topics(graph, (), "/", True)) == 4  # never service events or actions


def test_record_over_dds(ros, tmp_path):
    sim = ros.node("sim")
    map_pub = sim.create_publisher(OccupancyGrid, "/herd/map", LATCHED_QOS)
    map_pub.publish(_grid(7))  # latched before the recorder exists
    sheep_pub = sim.create_publisher(PoseArray, "/herd/sheep", 10)
    dog_pub = sim.create_publisher(PoseStamped, "/herd/shepherd", 10)
    clock_pub = sim.create_publisher(Clock, "/clock", 10)
    other_pub = sim.create_publisher(String, "/elsewhere/chatter", 10)
    event_pub = sim.create_publisher(String, "/herd/plan/_service_event", 10)

    rec = _recorder(ros, tmp_path / "rec.mcap")
    wanted = ["/clock", "/herd/map", "/herd/sheep", "/herd/shepherd"]
    assert ros.spin_until(lambda: rec.recorded_topics == wanted and _matched(
        rec._subscriptions_by_topic.values(), (sheep_pub, dog_pub, clock_pub)))
    assert ros.spin_until(lambda: rec.received >= 1)  # the latched map
    n = 25
    for i in range(n):
        sheep_pub.publish(_sheep(i))
        dog_pub.publish(_shepherd(i))
        clock_pub.publish(Clock(clock=rclpy.time.Time(seconds=i).to_msg()))
        other_pub.publish(String(data="not recorded"))
        event_pub.publish(String(data="never recorded"))
        ros.executor.spin_once(timeout_sec=0.001)
    assert ros.spin_until(lambda: rec.received >= 1 + 3 * n)
    # A topic that appears while recording is picked up too.
    goal_pub = sim.create_publisher(PointStamped, "/herd/goal", LATCHED_QOS)
    goal = PointStamped()
    goal.point.x = 42.0
    goal_pub.publish(goal)
    assert ros.spin_until(lambda: rec.received >= 2 + 3 * n)
    assert rec.received == 2 + 3 * n
    rec.close()

    info = read_info(tmp_path / "rec.mcap")
    assert {t.name: (t.type, t.count) for t in info.topics} == {
        "/clock": ("rosgraph_msgs/msg/Clock", n),
        "/herd/goal": ("geometry_msgs/msg/PointStamped", 1),
        "/herd/map": ("nav_msgs/msg/OccupancyGrid", 1),
        "/herd/sheep": ("geometry_msgs/msg/PoseArray", n),
        "/herd/shepherd": ("geometry_msgs/msg/PoseStamped", n)}
    assert info.topic("/herd/map").latched and info.topic("/herd/goal").latched
    assert not info.topic("/herd/sheep").latched
    (offer,) = info.topic("/herd/sheep").offered_qos
    assert (offer.reliability, offer.durability) == ("reliable", "volatile")
    pub_info = sim.get_publishers_info_by_topic("/herd/sheep")[0]
    assert info.topic("/herd/sheep").type_hash == str(pub_info.topic_type_hash)
    assert info.topic("/herd/sheep").type_hash.startswith("RIHS01_")
    got = {}
    for topic, msg, log_ns, pub_ns in iter_messages(tmp_path / "rec.mcap"):
        got.setdefault(topic, []).append(msg)
        assert log_ns >= pub_ns > 0
    assert got["/herd/sheep"] == [_sheep(i) for i in range(n)]
    assert got["/herd/shepherd"] == [_shepherd(i) for i in range(n)]
    assert got["/herd/map"] == [_grid(7)] and got["/herd/goal"] == [goal]


def _source_bag(path, steps=30, with_clock=True, dt_ns=3_000_000):
    """A bag like the simulator's: latched map (republished once), sheep, shepherd, clock."""
    base = 1_700_000_000_000_000_000
    with BagWriter(path) as w:
        w.add_topic("/herd/map", "nav_msgs/msg/OccupancyGrid", [LATCHED])
        w.add_topic("/herd/sheep", "geometry_msgs/msg/PoseArray", [QosRecord()])
        w.add_topic("/herd/shepherd", "geometry_msgs/msg/PoseStamped", [QosRecord()])
        if with_clock:
            w.add_topic("/clock", "rosgraph_msgs/msg/Clock", [QosRecord()])
        w.write("/herd/map", serialize_message(_grid(1)), base)
        for i in range(steps):
            t = base + (i + 1) * dt_ns
            if with_clock:
                w.write("/clock", serialize_message(Clock(
                    clock=rclpy.time.Time(nanoseconds=t).to_msg())), t)
            w.write("/herd/sheep", serialize_message(_sheep(i)), t + 1)
            w.write("/herd/shepherd", serialize_message(_shepherd(i)), t + 2)
            if i == steps // 2:
                w.write("/herd/map", serialize_message(_grid(2)), t + 3)  # a reset
    return path, base


def _decoded(path):
    out = {}
    for topic, msg, _l, _p in iter_messages(path):
        out.setdefault(topic, []).append(msg)
    return out


def test_replay_into_recorder_gives_equal_bag_and_map_stays_latched(ros, tmp_path):
    src, _base = _source_bag(tmp_path / "src.mcap")
    expected = read_info(src).message_count
    rec = _recorder(ros, tmp_path / "again.mcap")
    player = _player(ros, bag=str(src), ack_timeout=3.0)
    assert ros.spin_until(lambda: len(rec.recorded_topics) == 4 and _matched(
        rec._subscriptions_by_topic.values(), player._publishers_by_topic.values()))
    control = ros.node("control")
    resume = control.create_client(Trigger, "/play/resume")
    assert ros.spin_until(resume.service_is_ready)
    reply = resume.call_async(Trigger.Request())
    assert ros.spin_until(reply.done) and reply.result().success
    assert ros.spin_until(lambda: rec.received >= expected, timeout=20.0), rec.received
    assert player.generate_clock is False  # the bag's own /clock is replayed

    # A subscriber that joins after playback still gets the (last) map: latching survived.
    late = ros.node("late")
    maps = []
    late.create_subscription(OccupancyGrid, "/herd/map", maps.append, LATCHED_QOS)
    assert ros.spin_until(lambda: maps)
    assert maps[0] == _grid(2)
    assert ros.spin_until(lambda: player.finished.done(), timeout=10.0)
    assert player.finished.result().messages == expected
    rec.close()

    a, b = read_info(src), read_info(tmp_path / "again.mcap")
    assert {t.name: (t.type, t.count) for t in a.topics} == {
        t.name: (t.type, t.count) for t in b.topics}
    assert [t.latched for t in a.topics] == [t.latched for t in b.topics]
    assert _decoded(src) == _decoded(tmp_path / "again.mcap")


def test_player_clock_filter_offset_and_rate(ros, tmp_path):
    dt = 25_000_000
    src, base = _source_bag(tmp_path / "noclock.mcap", steps=20, with_clock=False, dt_ns=dt)
    listener = ros.node("listener", parameter_overrides=[Parameter("use_sim_time", value=True)])
    sheep, maps, clocks, arrival, wall = [], [], [], [], []

    def on_sheep(msg):
        sheep.append(msg)
        arrival.append(listener.get_clock().now().nanoseconds)
        wall.append(time.monotonic())

    subs = [listener.create_subscription(PoseArray, "/herd/sheep", on_sheep, 50),
            listener.create_subscription(OccupancyGrid, "/herd/map", maps.append, LATCHED_DEEP),
            listener.create_subscription(Clock, "/clock", clocks.append, 50)]
    offset_s = 0.26  # skips sheep 0..9 (at base + 25..250 ms) and the first map (at base)
    player = _player(ros, bag=str(src), topics=["/herd/sheep", "/herd/map"],
                     start_offset=offset_s, rate=10.0, ack_timeout=0.0)
    assert player.generate_clock
    assert ros.spin_until(lambda: _matched(subs))
    player.resume()
    last = base + 20 * dt + 1  # bag time of the last sheep

    def clock_now(msgs):
        return msgs[-1].clock.sec * 10**9 + msgs[-1].clock.nanosec if msgs else 0

    assert ros.spin_until(lambda: player.finished.done() and len(sheep) == 10
                          and len(maps) == 2 and clock_now(clocks) >= last, timeout=15.0), (
        player.finished.done(), len(sheep), len(maps), clock_now(clocks) - last)
    assert sheep == [_sheep(i) for i in range(10, 20)]
    assert maps == [_grid(1), _grid(2)]  # the latched state before the offset, then the reset
    assert listener.count_publishers("/herd/shepherd") == 0  # filtered out
    stamps = [c.clock.sec * 10**9 + c.clock.nanosec for c in clocks]
    start = base + int(offset_s * 1e9)
    assert stamps[0] == start and stamps == sorted(stamps) and stamps[-1] == last
    # use_sim_time nodes follow the bag (the clock and the data are separate topics, so a
    # message may overtake its clock tick, but never by more than one step).
    assert all(a >= base + (10 + k) * dt for k, a in enumerate(arrival))
    assert ros.spin_until(lambda: listener.get_clock().now().nanoseconds == last)
    # 225 ms of bag time at rate 10 plays in about 23 ms (rate 1 would take 225 ms).
    assert wall[-1] - wall[0] < 0.2
    assert player.stats.messages == 12


def test_player_start_offset_republishes_latched_state(ros, tmp_path):
    src, _ = _source_bag(tmp_path / "s.mcap", steps=10, with_clock=False)
    late_maps = []
    node = ros.node("viewer")
    sub = node.create_subscription(OccupancyGrid, "/herd/map", late_maps.append, LATCHED_DEEP)
    player = _player(ros, bag=str(src), topics=["/herd/map"], start_offset=0.0005, clock="off")
    assert ros.spin_until(lambda: _matched([sub]))
    player.resume()
    assert ros.spin_until(lambda: len(late_maps) == 2)
    assert late_maps == [_grid(1), _grid(2)]  # the map from before the offset, then the reset
    assert player._clock_pub is None


def test_player_loops_until_stopped(ros, tmp_path):
    src, _ = _source_bag(tmp_path / "s.mcap", steps=5, with_clock=False, dt_ns=1_000_000)
    node = ros.node("watcher")
    dogs = []
    sub = node.create_subscription(PoseStamped, "/herd/shepherd", dogs.append, 100)
    player = _player(ros, bag=str(src), topics=["/herd/shepherd"], loop=True, rate=5.0,
                     clock="off")
    assert ros.spin_until(lambda: _matched([sub]))
    player.resume()
    assert ros.spin_until(lambda: len(dogs) >= 15)
    assert dogs[:15] == [_shepherd(i % 5) for i in range(15)]
    player.stop()
    assert player.stats.passes >= 2 and player.finished.done()  # stopping ends playback


def test_player_rejects_bad_input_at_start(ros, tmp_path):
    with pytest.raises(BagNotFoundError, match="missing.mcap"):
        Player(context=ros.ctx, parameter_overrides=[
            Parameter("bag", value=str(tmp_path / "missing.mcap"))])
    src, _ = _source_bag(tmp_path / "s.mcap", steps=2)
    with pytest.raises(ValueError, match="/herd/nope"):
        Player(context=ros.ctx, parameter_overrides=[
            Parameter("bag", value=str(src)), Parameter("topics", value=["/herd/nope"])])
    with pytest.raises(BagWriteError, match="does not exist"):
        Recorder(context=ros.ctx, parameter_overrides=[
            Parameter("output", value=str(tmp_path / "no" / "dir" / "x.mcap"))])


# --- recorder as a real process ---------------------------------------------------------------


def _spawn_recorder(domain, output, *extra):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    cmd = [sys.executable, "-m", "herd_sim.bag.recorder_node", "-o", str(output), *extra,
           "--ros-args", "-p", "discovery_period:=0.05", "-p", "flush_interval:=0.1",
           "-p", "chunk_size:=4096"]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _recoverable(path):
    try:
        return salvage(path, None).messages
    except Exception:
        return 0


def _publish_sheep(ros, pub, start, count):
    for i in range(start, start + count):
        pub.publish(_sheep(i))
        ros.executor.spin_once(timeout_sec=0.001)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_recorder_process_finishes_the_file_on_signal(ros, tmp_path, sig):
    out = tmp_path / "proc.mcap"
    proc = _spawn_recorder(ros.domain, out)
    try:
        sim = ros.node("sim")
        # History deep enough for every message: nothing is lost while matching settles.
        pub = sim.create_publisher(PoseArray, "/herd/sheep", 100)
        assert ros.spin_until(lambda: pub.get_subscription_count() >= 1, timeout=20.0)
        _publish_sheep(ros, pub, 0, 40)
        assert wait_until(lambda: _recoverable(out) == 40, timeout=10.0)  # flushed by age
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert "wrote 40 messages" in err
    index = open_bag(out)  # complete: summary and rosbag2 metadata present
    assert index.message_count == 40 and index.rosbag2_metadata["message_count"] == 40


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_right_after_a_burst_still_gives_every_message_in_a_complete_bag(ros, tmp_path, sig):
    # The recorder takes queued messages every DRAIN_PERIOD; a signal only stops its loop
    # between two takes, and stopping takes what is still queued: nothing is cut or left behind.
    out = tmp_path / "burst.mcap"
    proc = _spawn_recorder(ros.domain, out, "/herd/sheep")
    try:
        sim = ros.node("sim")
        pub = sim.create_publisher(PoseArray, "/herd/sheep", 1000)
        assert ros.spin_until(lambda: pub.get_subscription_count() >= 1, timeout=20.0)
        pub.publish(_sheep(0))  # the recorder's side of the match is up once this is in the bag
        assert wait_until(lambda: _recoverable(out) == 1, timeout=10.0)
        n = 400
        for i in range(1, n):
            pub.publish(_sheep(i))
        time.sleep(0.05)  # delivered (loopback), most of it still queued at the recorder
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=15)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    index = open_bag(out)
    assert index.message_count == n, err
    assert [msg for _t, msg, _l, _p in iter_messages(out)] == [_sheep(i) for i in range(n)]


def test_a_publisher_with_an_incompatible_qos_on_a_recorded_topic_is_reported_once(ros, tmp_path):
    sim = ros.node("sim")
    pub = sim.create_publisher(PoseArray, "/herd/sheep", 10)  # reliable: recorded reliable
    rec = _recorder(ros, tmp_path / "qos.mcap")
    assert ros.spin_until(lambda: rec.recorded_topics == ["/herd/sheep"])
    assert not rec._warned
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    other = ros.node("other").create_publisher(PoseArray, "/herd/sheep", best_effort)
    assert ros.spin_until(lambda: "/herd/sheep/qos" in rec._warned)
    assert other.get_subscription_count() == 0  # DDS does not match it: the warning says why
    assert pub.get_subscription_count() == 1


def test_sigkill_mid_run_leaves_a_recoverable_bag(ros, tmp_path, capsys):
    out = tmp_path / "killed.mcap"
    proc = _spawn_recorder(ros.domain, out, "/herd/sheep")
    try:
        sim = ros.node("sim")
        pub = sim.create_publisher(PoseArray, "/herd/sheep", 200)
        assert ros.spin_until(lambda: pub.get_subscription_count() >= 1, timeout=20.0)
        _publish_sheep(ros, pub, 0, 60)
        assert wait_until(lambda: _recoverable(out) == 60, timeout=10.0)
        _publish_sheep(ros, pub, 60, 60)  # still arriving when the recorder dies
        proc.kill()
        proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == -signal.SIGKILL
    with pytest.raises(BagTruncatedError, match="killed.mcap"):
        open_bag(out)
    fixed = tmp_path / "fixed.mcap"
    assert recover_main([str(out), str(fixed)]) == 0
    assert "recovered" in capsys.readouterr().out
    got = [msg for _t, msg, _l, _p in iter_messages(fixed)]
    assert 60 <= len(got) <= 120
    assert got == [_sheep(i) for i in range(len(got))]


def test_recorder_process_rejects_unwritable_output_at_start(tmp_path):
    bad = tmp_path / "no_such_dir" / "x.mcap"
    proc = _spawn_recorder(next_domain_id(), bad)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 1
    assert "x.mcap" in err and "does not exist" in err
    assert not bad.parent.exists()


def test_executables_are_installed():
    ament = pytest.importorskip("ament_index_python")
    try:
        prefix = Path(ament.get_package_prefix("herd_sim"))
    except ament.PackageNotFoundError:
        pytest.skip("herd_sim is not built (colcon build)")
    for exe in ("record", "play", "bag_info", "bag_recover"):
        assert (prefix / "lib" / "herd_sim" / exe).is_file(), exe
