"""The bring-up's readiness rule: the simulator starts only when the recorder holds every herd
topic that has a publisher (pure: graph snapshots as dicts, no ROS)."""

import pytest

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


def test_the_planner_option_sets_the_controllers_planner_and_rows_show_its_source():
    import argparse

    from herd_sim.bringup import (BringupError, _episode_rows, controller_parameters, merge_controller_status,
                                  planner_parameters, simulator_parameters)

    def args(planner, params=(), planner_params=(), sim_params=()):
        return argparse.Namespace(model=None, fallback="", param=list(params), planner=planner,
                                  planner_param=list(planner_params), sim_param=list(sim_params))

    assert controller_parameters(args(True))["planner"] == "node"
    assert controller_parameters(args(False))["planner"] == "inprocess"
    assert controller_parameters(args(True, ["planner_timeout_s:=3.0"]))["planner_timeout_s"] == "3.0"
    assert planner_parameters(args(True, planner_params=["n_nodes:=400"])) == {"n_nodes": "400"}
    assert simulator_parameters(args(True, sim_params=["decision_timeout_s:=15.0", "resend_s:=1"])) == {
        "decision_timeout_s": "15.0", "resend_s": "1"}
    with pytest.raises(BringupError, match="--sim-param takes NAME:=VALUE"):
        simulator_parameters(args(True, sim_params=["decision_timeout_s=15"]))
    end = {"episode": "0", "seed": "0", "status": "success", "steps": "612", "shepherd_path_m": "188.1",
           "flock_path_m": "50.9"}
    status = {"0": {"episode": "0", "planner": "node", "planner_source": "fallback", "planner_wait_s": "1.502",
                    "planner_fallbacks": "1", "planner_reason": "no planner field ...", "other": "x"}}
    merged = merge_controller_status(dict(end), status)
    assert merged["planner_source"] == "fallback" and "other" not in merged
    row = _episode_rows([merged]).splitlines()[-1]
    assert "fallback" in row and "1.502" in row
    assert merge_controller_status(dict(end, episode="1"), status) == dict(end, episode="1")


def test_any_exit_of_a_process_but_the_simulator_is_a_failure_of_the_run(tmp_path):
    """A controller, planner or recorder that exits before the run is over, cleanly (exit 0:
    SIGINT from outside) or not, ends the run; the simulator's exit is its normal end (found by
    tests/test_faults.py: a controller stopped with SIGINT went unnoticed and the next episode
    waited start_timeout_s for it)."""
    import os
    import sys
    import time

    from herd_sim.bringup import Stack

    stack = Stack(tmp_path, dict(os.environ))
    quick = [sys.executable, "-c", "import sys; sys.exit(int(sys.argv[1]))"]
    stack.start("record", quick + ["0"])
    stack.start("controller", quick + ["3"])
    stack.start("simulator", quick + ["0"])
    stack.start("planner", [sys.executable, "-c", "import time; time.sleep(60)"])
    deadline = time.monotonic() + 30
    while len(stack.failed()) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    try:
        assert sorted(stack.failed()) == ["controller (exit 3)", "record (exit 0)"]
    finally:
        stack.stop(grace=5.0)
    assert all(p.poll() is not None for _, p in stack.procs)


def test_the_realtime_factor_needs_realtime_mode_and_its_range(capsys):
    import pytest

    from herd_sim.bringup import main

    for argv, message in ((["--realtime-factor", "2"], "--realtime-factor needs --mode realtime"),
                          (["--mode", "realtime", "--realtime-factor", "500"], "must be in [0.01, 100]"),
                          (["--mode", "realtime", "--realtime-factor", "nan"], "must be in [0.01, 100]")):
        with pytest.raises(SystemExit) as err:
            main(["--controller", _any_controller(), *argv])
        assert err.value.code == 2 and message in capsys.readouterr().err


def _any_controller() -> str:
    from herd_sim.controllers import available

    return available()[0]
