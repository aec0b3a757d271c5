"""Fuzzed bag files: damaged input gives a clear error naming the file, never a stray exception
or a hang.

A small valid herd bag (two episodes' states, goal, map, episode statuses; several lz4 chunks)
is written once per module and mutated by hypothesis: truncated at any byte, bit-flipped at
any bytes, emptied, or written with the wrong schema for a herd topic (another message type, or
bytes that are no CDR of the declared type). For every mutant, each of the bag tools that read
it (``open_bag``, ``read_info``, ``iter_messages`` with both decoders, ``report_bag``,
``salvage`` and the player's read path ``open_bag`` + ``iter_raw``):

- returns normally, or raises a :class:`herd_sim.bag.BagError` (the typed errors the tools
  document; ``NoStatesError`` is one) whose message names the file;
- a message that does not decode is named by its topic and log time in the error;
- finishes within ``HANG_S`` seconds (an alarm turns a hang into a failure).
"""

from __future__ import annotations

import signal
from contextlib import contextmanager

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from rclpy.serialization import serialize_message

from herd_sim import messages as m
from herd_sim.bag import BagError, BagWriter, QosRecord, iter_messages, iter_raw, open_bag, read_info, salvage
from herd_sim.bag.report import report_bag
from herd_sim.world import World

EXAMPLES = settings().max_examples
HANG_S = 20
DT = 0.05
LATCHED = QosRecord(history="keep_last", depth=1, durability="transient_local")
STREAM = QosRecord()
TOPICS = {"/herd/episode": "diagnostic_msgs/msg/DiagnosticStatus",
          "/herd/goal": "geometry_msgs/msg/PointStamped",
          "/herd/map": "nav_msgs/msg/OccupancyGrid",
          "/herd/sheep": "geometry_msgs/msg/PoseArray",
          "/herd/sheep/state": "sensor_msgs/msg/PointCloud2",
          "/herd/shepherd": "geometry_msgs/msg/PoseStamped"}


def _herd_messages():
    """``[(topic, msg)]`` of a two-episode run, in publish order."""
    world = World(30.0, 20.0, obstacles=[[(0, 0), (4, 0), (4, 3), (0, 3)]], goal=(15, 16), goal_radius=3.0)
    out = []
    for ep, first in enumerate((0, 40)):
        stamp = m.sim_time(first, DT)
        out.append(("/herd/map", m.occupancy_grid(world, stamp)))
        out.append(("/herd/goal", m.point_stamped(np.array([15.0, 16.0]), stamp)))
        out.append(("/herd/episode", m.episode_status(dict(episode=ep, seed=ep, status="running", dt=DT,
                                                           goal_radius=3.0))))
        for k in range(20):
            t = m.sim_time(first + 2 * k, DT)
            sheep = np.array([[20.0 - 0.2 * k, 10.0], [21.0, 11.0 + 0.1 * k]])
            out.append(("/herd/sheep", m.sheep_pose_array(sheep, np.zeros_like(sheep), t)))
            out.append(("/herd/sheep/state", m.sheep_state_cloud(sheep, np.ones_like(sheep), t)))
            out.append(("/herd/shepherd", m.shepherd_pose(np.array([5.0 + k, 5.0]), np.zeros(2), t)))
        out.append(("/herd/episode", m.episode_status(dict(episode=ep, seed=ep, status="timeout", steps=38, dt=DT,
                                                           goal_radius=3.0))))
    return out


def _write(path, messages, types=TOPICS, data=None):
    qos = {"/herd/goal": LATCHED, "/herd/map": LATCHED}
    with BagWriter(path, chunk_size=2048) as w:
        for name, type_name in types.items():
            w.add_topic(name, type_name, [qos.get(name, STREAM)])
        t = 1_700_000_000_000_000_000
        for topic, msg in messages:
            t += 1_000_000
            w.write(topic, data(topic, msg) if data else serialize_message(msg), t)
    return path


@pytest.fixture(scope="module")
def valid_bag(tmp_path_factory):
    """The bag every mutant starts from (and it reads cleanly)."""
    path = _write(tmp_path_factory.mktemp("bag") / "valid.mcap", _herd_messages())
    assert len(report_bag(path).episodes) == 2
    return path


class Hang(Exception):
    pass


@contextmanager
def _no_hang(what):
    def alarm(_sig, _frame):
        raise Hang(f"{what} did not finish within {HANG_S} s")
    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(HANG_S)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


TOOLS = {
    "open_bag": open_bag,
    "read_info": read_info,
    "iter_messages(auto)": lambda p: list(iter_messages(p)),
    "iter_messages(dynamic)": lambda p: list(iter_messages(p, decode="dynamic")),
    "report_bag": report_bag,
    "player read path": lambda p: [r.topic for r in iter_raw(open_bag(p).path)],
}


def _every_tool_fails_cleanly(path, tmp_dir, record_named=False):
    """Each tool returns or raises a BagError naming ``path`` (and, when ``record_named``, the
    record's topic); nothing hangs."""
    outcomes = {}
    for name, tool in TOOLS.items():
        with _no_hang(name):
            try:
                tool(path)
            except BagError as err:
                assert str(path) in str(err), f"{name}: error does not name the file: {err}"
                outcomes[name] = err
            else:
                outcomes[name] = None
    with _no_hang("salvage"):
        try:
            salvage(path, tmp_dir / "salvaged.mcap", overwrite=True)
        except BagError as err:
            assert str(path) in str(err), f"salvage: error does not name the file: {err}"
    return outcomes


def _mutant(tmp_path_factory, data: bytes):
    path = tmp_path_factory.mktemp("mutant") / "mutant.mcap"
    path.write_bytes(data)
    return path


FUZZ = settings(max_examples=max(5, EXAMPLES // 2), suppress_health_check=[HealthCheck.function_scoped_fixture])
FUZZ_WRITES = settings(FUZZ, max_examples=max(4, EXAMPLES // 4))  # each example writes a bag


@FUZZ
@given(fraction=st.floats(0.0, 1.0, exclude_max=True))
@example(fraction=0.0)
@example(fraction=0.5)
def test_a_truncated_bag_gives_a_clear_error_naming_the_file(valid_bag, tmp_path_factory, fraction):
    """Cut at any byte: every tool fails cleanly (report_bag may salvage the complete chunks)."""
    data = valid_bag.read_bytes()
    cut = _mutant(tmp_path_factory, data[:int(len(data) * fraction)])
    outcomes = _every_tool_fails_cleanly(cut, cut.parent)
    assert outcomes["open_bag"] is not None  # a truncated bag never passes as complete


@FUZZ
@given(flips=st.lists(st.tuples(st.floats(0.0, 1.0, exclude_max=True), st.integers(0, 7)), min_size=1, max_size=4))
@example(flips=[(0.999, 3)])  # in the footer / summary
@example(flips=[(0.0, 0)])  # the magic
@example(flips=[(0.78125, 0)])  # a schema's text in the summary: its parser raised InvalidResourceName
def test_a_bit_flipped_bag_gives_a_clear_error_naming_the_file(valid_bag, tmp_path_factory, flips):
    """Flip any bits anywhere: every tool returns or fails cleanly."""
    data = valid_bag.read_bytes()
    mutated = bytearray(data)
    for where, bit in flips:
        mutated[int(where * len(data))] ^= 1 << bit
    path = _mutant(tmp_path_factory, bytes(mutated))
    _every_tool_fails_cleanly(path, path.parent)


def test_an_empty_bag_gives_a_clear_error_naming_the_file(tmp_path):
    path = tmp_path / "empty.mcap"
    path.write_bytes(b"")
    outcomes = _every_tool_fails_cleanly(path, tmp_path)
    assert all(err is not None for err in outcomes.values())


WRONG_TYPES = st.sampled_from(["geometry_msgs/msg/PointStamped", "std_msgs/msg/String", "sensor_msgs/msg/PointCloud2",
                               "geometry_msgs/msg/PoseArray", "nav_msgs/msg/OccupancyGrid"])


@FUZZ_WRITES
@given(topic=st.sampled_from(sorted(TOPICS)), declared=WRONG_TYPES)
@example(topic="/herd/sheep", declared="geometry_msgs/msg/PointStamped")
@example(topic="/herd/sheep/state", declared="geometry_msgs/msg/PoseArray")
def test_a_topic_recorded_under_another_schema_gives_a_clear_error(tmp_path_factory, topic, declared):
    """A herd topic whose schema is another message type (the data still the herd message):
    every tool fails cleanly; the reader's decode error names the topic."""
    types = dict(TOPICS, **{topic: declared})
    path = _write(tmp_path_factory.mktemp("schema") / "wrong_schema.mcap", _herd_messages(), types)
    outcomes = _every_tool_fails_cleanly(path, path.parent)
    for name in ("iter_messages(dynamic)", "report_bag"):
        err = outcomes[name]
        if err is not None and "does not decode" in str(err):
            assert topic in str(err)


@FUZZ_WRITES
@given(topic=st.sampled_from(sorted(TOPICS)), payload=st.binary(max_size=64))
@example(topic="/herd/sheep/state", payload=b"\x00\x01\x00\x00")
@example(topic="/herd/sheep", payload=b"")
def test_messages_that_are_not_their_declared_type_give_a_clear_error(tmp_path_factory, topic, payload):
    """Arbitrary bytes as the messages of one herd topic: every tool fails cleanly, and the
    decode error names the topic and the record's log time."""
    path = _write(tmp_path_factory.mktemp("payload") / "bad_payload.mcap", _herd_messages(),
                  data=lambda t, msg: payload if t == topic else serialize_message(msg))
    outcomes = _every_tool_fails_cleanly(path, path.parent)
    err = outcomes["iter_messages(dynamic)"]
    if err is not None:
        assert topic in str(err) and " at 17" in str(err)  # log times are 17... ns


def _cloud_with(layout):
    """A ``sheep/state`` cloud that decodes but is not the simulator's layout."""
    from sensor_msgs.msg import PointCloud2, PointField

    msg = m.sheep_state_cloud(np.zeros((2, 2)), np.zeros((2, 2)), m.sim_time(0, DT))
    if layout == "fields":
        msg.fields = [PointField(name="x", offset=0, datatype=PointField.FLOAT32, count=1)]
    elif layout == "width":
        msg.width = 7
    elif layout == "ragged":
        msg.data = msg.data[:-3]
    return msg if isinstance(msg, PointCloud2) else None


@pytest.mark.parametrize("layout", ["fields", "width", "ragged"])
def test_a_sheep_state_cloud_of_another_layout_is_a_clear_error_naming_file_and_record(tmp_path, layout):
    """report_bag reads ``sheep/state`` when there is no ``sheep`` PoseArray: a cloud of another
    layout is a BagError naming the file, the topic and the record's log time (was a bare
    ValueError from the cloud conversion)."""
    types = {k: v for k, v in TOPICS.items() if k != "/herd/sheep"}
    messages = [(t, msg) for t, msg in _herd_messages() if t != "/herd/sheep"]
    k = next(i for i, (t, _m) in enumerate(messages) if t == "/herd/sheep/state")
    messages[k] = ("/herd/sheep/state", _cloud_with(layout))
    path = _write(tmp_path / "cloud.mcap", messages, types)
    with pytest.raises(BagError) as err:
        report_bag(path)
    assert str(path) in str(err.value) and "/herd/sheep/state" in str(err.value) and " at 17" in str(err.value)
