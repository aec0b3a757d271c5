"""The bring-up's readiness rule: the simulator starts only when the recorder holds every herd
topic that has a publisher (pure: graph snapshots as dicts, no ROS)."""

from herd_sim.bringup import RECORDER_NODE, unrecorded_topics


def test_a_published_herd_topic_without_the_recorder_on_it_is_missing():
    graph = {"/herd/shepherd/force": (1, {RECORDER_NODE}), "/herd/policy/mode": (1, set()),
             "/herd/local_view": (1, {"viewer"})}
    assert unrecorded_topics(graph) == ["/herd/local_view", "/herd/policy/mode"]
    graph["/herd/policy/mode"] = (1, {RECORDER_NODE})
    graph["/herd/local_view"] = (1, {"viewer", RECORDER_NODE})
    assert unrecorded_topics(graph) == []


def test_topics_the_recorder_cannot_or_would_not_take_do_not_hold_the_start():
    graph = {"/herd/sheep/state": (0, {"bringup", "simple_controller"}),  # no publisher yet: no QoS to match
             "/rosout": (3, set()), "/parameter_events": (4, set()),       # outside the namespace
             "/herd/reset/_service_event": (1, set())}                     # never recorded
    assert unrecorded_topics(graph) == []
    assert unrecorded_topics({"/other/x": (1, set())}, namespace="/other") == ["/other/x"]
