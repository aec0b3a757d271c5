"""The viz node's pure parts (herd_sim.viz: no rclpy), the shipped Foxglove layout, and the
progress bars' helper."""

import json
import math
import re
import threading
from pathlib import Path

import numpy as np
import pytest

from herd_sim import viz
from herd_sim.bag.qos import QosRecord
from herd_sim.bag.schema import SchemaError, ros2msg_schema

ROOT = Path(__file__).resolve().parents[3]
LAYOUT = ROOT / "src" / "herd_sim" / "foxglove" / "herd.json"

STREAM = QosRecord(history="keep_last", depth=10, reliability="reliable", durability="volatile")
LATCHED = QosRecord(history="keep_last", depth=1, reliability="reliable", durability="transient_local")
EVENTS = QosRecord(history="keep_last", depth=100, reliability="reliable", durability="transient_local")


# -- topic -> channel ---------------------------------------------------------------------------

def test_a_stream_topic_is_a_cdr_channel_with_the_bag_recorders_ros2msg_schema():
    spec = viz.channel_spec("/herd/sheep", "geometry_msgs/msg/PoseArray", [STREAM])
    assert (spec.topic, spec.schema_name, spec.message_encoding, spec.schema_encoding) == (
        "/herd/sheep", "geometry_msgs/msg/PoseArray", "cdr", "ros2msg")
    assert spec.schema == ros2msg_schema("geometry_msgs/msg/PoseArray")  # the bag's text, not a copy
    assert "MSG: geometry_msgs/Pose" in spec.schema and not spec.latched
    # the short form names the same type
    assert viz.channel_spec("/herd/sheep", "geometry_msgs/PoseArray", [STREAM]).schema_name == spec.schema_name


def test_late_clients_get_as_many_messages_as_the_publishers_keep():
    assert viz.latched_depth([LATCHED]) == 1
    assert viz.latched_depth([EVENTS]) == 100
    assert viz.latched_depth([LATCHED, EVENTS]) == 100
    assert viz.latched_depth([LATCHED, STREAM]) == 0  # a volatile publisher: DDS would not latch either
    assert viz.latched_depth([]) == 0 and viz.latched_depth([STREAM]) == 0
    keep_all = QosRecord(history="keep_all", depth=0, durability="transient_local")
    assert viz.latched_depth([keep_all]) == 1
    deep = QosRecord(history="keep_last", depth=5000, durability="transient_local")
    assert viz.latched_depth([deep]) == viz.MAX_LATCHED
    assert viz.channel_spec("/herd/map", "nav_msgs/msg/OccupancyGrid", [LATCHED]).latched


def test_an_uninstalled_or_malformed_type_is_refused():
    with pytest.raises(SchemaError):
        viz.channel_spec("/herd/x", "no_such_pkg/msg/Nothing", [STREAM])
    with pytest.raises(ValueError):
        viz.channel_spec("/herd/x", "not a type", [STREAM])


# -- latched messages for late clients -------------------------------------------------------------

class Sink:
    def __init__(self):
        self.sent = []

    def __call__(self, key, data, t):
        self.sent.append((key, data, t))


def test_a_client_subscribing_late_gets_the_kept_message_of_a_latched_topic():
    relay, sink = viz.LatchedRelay(), Sink()
    relay.configure("/herd/map", 1)
    relay.message("/herd/map", b"map-1", 10, sink)
    relay.message("/herd/map", b"map-2", 20, sink)
    assert sink.sent == [("/herd/map", b"map-1", 10), ("/herd/map", b"map-2", 20)]  # forwarded live
    assert relay.kept("/herd/map") == [(b"map-2", 20)]
    sink.sent.clear()
    assert relay.subscribed("/herd/map") and relay.pending()
    assert relay.flush(sink) == 1
    assert sink.sent == [("/herd/map", b"map-2", 20)]  # the last one, with its own log time
    assert relay.flush(sink) == 0 and not relay.pending()  # once


def test_events_are_replayed_in_order_and_before_a_newer_message():
    relay, sink = viz.LatchedRelay(), Sink()
    relay.configure("/herd/episode", 3)
    for i in range(5):
        relay.message("/herd/episode", b"e%d" % i, i, sink)
    sink.sent.clear()
    relay.subscribed("/herd/episode")
    relay.message("/herd/episode", b"e5", 5, sink)  # arrives before the flush: the replay goes first
    assert [d for _, d, _ in sink.sent] == [b"e2", b"e3", b"e4", b"e5"]
    assert relay.flush(sink) == 0


def test_volatile_topics_keep_nothing_and_owe_nothing():
    relay, sink = viz.LatchedRelay(), Sink()
    relay.configure("/herd/sheep", 0)
    relay.message("/herd/sheep", b"s", 1, sink)
    assert relay.kept("/herd/sheep") == [] and not relay.subscribed("/herd/sheep")
    assert relay.flush(sink) == 0 and relay.depth("/herd/sheep") == 0
    # reconfiguring keeps what is kept, up to the new depth
    relay.configure("/herd/map", 2)
    relay.message("/herd/map", b"a", 1, sink)
    relay.message("/herd/map", b"b", 2, sink)
    relay.configure("/herd/map", 1)
    assert relay.kept("/herd/map") == [(b"b", 2)]


def test_subscriptions_from_the_servers_thread_are_safe():
    relay, sink = viz.LatchedRelay(), Sink()
    relay.configure("/herd/map", 1)
    relay.message("/herd/map", b"m", 1, sink)
    threads = [threading.Thread(target=relay.subscribed, args=("/herd/map",)) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    sink.sent.clear()
    assert relay.flush(sink) == 1  # eight subscriptions before one flush: one replay


# -- derived values ---------------------------------------------------------------------------------

def test_the_flock_metrics_are_the_episodes_definitions():
    from herd_sim.episode import flock_centre, flock_radius

    sheep = np.array([[10.0, 10.0], [14.0, 10.0], [12.0, 16.0]])
    dog = np.array([30.0, 10.0])
    m = viz.flock_metrics(sheep, dog, goal=(12.0, 40.0))
    assert m["flock_radius_px"] == pytest.approx(float(flock_radius(sheep)))
    assert m["shepherd_flock_distance_px"] == pytest.approx(float(np.linalg.norm(dog - flock_centre(sheep))))
    assert m["goal_distance_px"] == pytest.approx(40.0 - 12.0)
    assert math.isnan(m["geodesic_distance_px"])  # no map yet
    assert all(math.isnan(v) for v in viz.flock_metrics(np.zeros((0, 2)), dog).values())
    assert viz.json_number(math.nan) is None and viz.json_number(2.5) == 2.5


def test_the_grid_geodesic_goes_around_a_wall():
    blocked = np.zeros((40, 40), dtype=np.uint8)
    blocked[20, 0:35] = 1  # a wall across y = 20 px with a gap at x >= 35
    g = viz.GridGeodesic(blocked, 1.0, (0.0, 0.0), goal=(5.5, 35.5))
    d = g.at((5.5, 5.5))
    # straight 30 px; around: to the gap at (35, 20) and back, 2 x (15 sqrt 2 + 15) = 72.4 px
    assert 72.0 < d < 76.0
    assert g.at((5.5, 35.5)) == 0.0
    # open grid: octile distance between cell centres
    g2 = viz.GridGeodesic(np.zeros((10, 10)), 1.0, (0.0, 0.0), goal=(0.5, 0.5))
    assert g2.at((3.5, 7.5)) == pytest.approx(3 * math.sqrt(2) + 4)
    # a closed box: unreachable
    box = np.zeros((20, 20), dtype=np.uint8)
    box[5, 5:15] = box[14, 5:15] = box[5:15, 5] = box[5:15, 14] = 1
    assert math.isnan(viz.GridGeodesic(box, 1.0, (0, 0), goal=(10.0, 10.0)).at((1.5, 1.5)))


def test_a_wide_map_is_coarsened_and_stays_close_to_the_full_resolution_distance():
    from herd_sim.episode import make_episode

    spec = make_episode("filter-0", 0)
    world = spec.scene.world
    occ = world.occupancy(1.0, 0.0)
    centre = spec.initial.sheep_pos[0].mean(axis=0)
    fine = viz.GridGeodesic(occ, 1.0, (0, 0), world.goal, max_cells=1000).at(centre)
    coarse = viz.GridGeodesic(occ, 1.0, (0, 0), world.goal).at(centre)  # 125 x 125 cells of 2 px
    assert fine > float(np.linalg.norm(centre - world.goal))  # the filter's wall is in the way
    assert coarse == pytest.approx(fine, rel=0.03)


def test_a_trail_is_bounded_and_skips_repeats():
    trail = viz.Trail(max_points=3)
    for p in [(0, 0), (0, 0), (1, 0), (2, 0), (3, 0)]:
        trail.add(p)
    assert list(trail.points) == [(1.0, 0.0), (2.0, 0.0), (3.0, 0.0)]
    trail.clear()
    assert not trail.points


def test_header_stamps_are_read_from_cdr_without_deserializing():
    from geometry_msgs.msg import PoseArray
    from rclpy.serialization import serialize_message

    msg = PoseArray()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345
    assert viz.header_stamp_ns(serialize_message(msg)) == 12 * 10**9 + 345
    assert viz.header_stamp_ns(b"\x00\x00\x00") is None


# -- the shipped layout -----------------------------------------------------------------------------

def _published_constants() -> set[str]:
    """Names of the herd_sim.topics constants some node creates a publisher for (source scan)."""
    found = set()
    for path in (ROOT / "src").glob("*/*/**/*.py"):
        if "/test/" in str(path):
            continue
        for line in path.read_text(errors="replace").splitlines():
            if "create_publisher(" in line:
                found.update(re.findall(r"\b(?:t|topics|T)\.([A-Z_]+)\b", line))
    return found


def test_the_layout_loads_and_names_only_topics_the_stack_publishes():
    from herd_sim import topics as t

    layout = json.loads(LAYOUT.read_text())
    assert {"configById", "layout"} <= set(layout)
    named = viz.layout_topics(layout)
    derived = set(viz.derived_topics("/herd"))
    published = {f"/herd/{getattr(t, c)}" for c in _published_constants() if not getattr(t, c).startswith("/")}
    assert {"/herd/sheep", "/herd/map", "/herd/local_view", "/herd/markers/roadmap"} <= published  # the scan works
    assert named - derived <= published, f"not published by any node: {sorted(named - derived - published)}"
    # what issue 26 asks the layout to show
    assert {"/herd/markers", "/herd/map", "/herd/sheep", "/herd/shepherd", "/herd/markers/roadmap",
            "/herd/local_view", "/herd/episode"} <= named
    assert derived <= named  # trails, sub-goal and the plotted metrics
    configs = layout["configById"]
    plots = " ".join(p["value"] for k, v in configs.items() if k.startswith("Plot!") for p in v["paths"])
    for field in ("flock_radius_px", "shepherd_flock_distance_px", "geodesic_distance_px"):
        assert field in plots and field in viz.METRICS_SCHEMA["properties"]
    assert any(k.startswith("3D!") for k in configs) and any(k.startswith("Image!") for k in configs)


def test_every_panel_of_the_layout_tree_has_a_config():
    layout = json.loads(LAYOUT.read_text())

    def leaves(node):
        if isinstance(node, str):
            yield node
        else:
            yield from leaves(node["first"])
            yield from leaves(node["second"])

    assert set(leaves(layout["layout"])) == set(layout["configById"])


def test_message_paths_name_their_topic():
    assert viz.path_topic("/herd/episode.values") == "/herd/episode"
    assert viz.path_topic('/herd/episode.values[:]{key=="steps"}.value') == "/herd/episode"
    assert viz.path_topic("/herd/viz/metrics.flock_radius_px") == "/herd/viz/metrics"
    assert viz.path_topic("/herd/sheep") == "/herd/sheep"


def test_the_layout_is_installed_with_the_package():
    setup = (ROOT / "src" / "herd_sim" / "setup.py").read_text()
    assert '("share/" + PACKAGE + "/foxglove", glob("foxglove/*.json"))' in setup
    assert "viz = herd_sim.viz_node:main" in setup


# -- progress bars ----------------------------------------------------------------------------------

def test_progress_bars_are_quiet_off_a_terminal_and_draw_when_asked(capsys):
    from herd_sim.progress import progress

    with progress(10) as bar:  # pytest's stderr is not a terminal
        bar.update(10)
    assert capsys.readouterr().err == ""
    with progress(4, enabled=True, unit="dec") as bar:
        bar.update(4)
    err = capsys.readouterr().err
    assert "4/4" in err and "dec/s" in err
