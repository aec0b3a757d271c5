"""The planner's field in the controller shell without rclpy or any planner (herd_sim.planning and
ControllerShell's wait: a toy field user stands in for the controllers above herd_sim)."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from herd_sim.controller_shell import ControllerShell
from herd_sim.planning import (FieldAssembler, PlannerField, PlannerFieldUser, cloud_columns, columns_cloud,
                               info_message, raster_key)
from herd_sim.worldmodel import FreeSpace

DT_NS = 250_000_000
SPACE = FreeSpace(np.zeros((50, 60), dtype=bool), 1.0, np.zeros(2))
GOAL = np.array([40.0, 30.0])
SHEEP = np.array([[10.0, 10.0], [12.0, 10.0]])


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


class FieldToy:
    """Answers force (1, 0) on the planner's field, (0, 1) when planning in-process."""

    name = "fieldtoy"

    def __init__(self, refuse: str = "", needs: bool = True):
        self.refuse, self.needs_planner_field = refuse, needs
        self.calls: list = []  # use_planner_field arguments (keys / None)
        self.using = None
        self.subgoal = None

    def use_planner_field(self, field, world):
        self.calls.append(None if field is None else field.key)
        if field is not None and self.refuse:
            return self.refuse
        self.using = field
        assert world.space is not None
        return ""

    def reset(self, world, cfg, seed):
        self.episode_field = self.using

    def act(self, obs):
        return np.array([1.0, 0.0]) if self.episode_field is not None else np.array([0.0, 1.0])


def field(key="k1", space=SPACE, goal=GOAL, error=""):
    return PlannerField(key, raster_key(space.blocked, space.resolution, space.origin), np.asarray(goal, float),
                        {"key": key}, error=error)


def shell_for(ctrl, clock, planner="node", timeout=1.5):
    shell = ControllerShell(ctrl, planner=planner, planner_timeout_s=timeout, clock=clock)
    shell.set_map(SPACE)
    shell.set_goal(GOAL)
    shell.set_episode({"scenario": "toy", "seed": "3", "episode": "0", "goal_radius": "10.0"})
    return shell


def state(shell, k):
    stamp = (k + 1) * DT_NS
    assert shell.sheep(stamp, SHEEP, np.zeros_like(SHEEP)) is None
    return shell.shepherd(stamp, [5.0, 5.0], [0.0, 0.0])


def test_the_toy_is_a_field_user():
    assert isinstance(FieldToy(), PlannerFieldUser)


def test_an_episode_waits_for_its_field_and_answers_when_it_arrives():
    clock, ctrl = Clock(), FieldToy()
    shell = shell_for(ctrl, clock)
    assert state(shell, 0) is None and shell.waiting
    clock.t += 0.4
    assert shell.poll() is None
    assert shell.set_field(field("other", goal=GOAL + 1.0)) is None  # another goal's field: still waiting
    clock.t += 0.2
    decision = shell.set_field(field("k1"))
    assert decision is not None and decision.stamp_ns == DT_NS and np.array_equal(decision.force, [1.0, 0.0])
    assert not shell.waiting and ctrl.calls == ["k1"]
    st = shell.episode_status
    assert (st["planner_source"], st["planner_field"], st["planner_wait_s"], st["planner_waits"]) == ("node", "k1", "0.600", 1)
    assert (st["scenario"], st["seed"], st["episode"]) == ("toy", "3", "0")
    assert np.array_equal(state(shell, 1).force, [1.0, 0.0])  # the episode goes on without waiting


def test_no_field_within_the_timeout_plans_in_process_and_a_late_field_waits_for_the_next_episode(caplog):
    clock, ctrl = Clock(), FieldToy()
    shell = shell_for(ctrl, clock)
    assert state(shell, 0) is None
    clock.t += 1.0
    assert state(shell, 1) is None  # a newer state (the simulator moved on): held instead
    assert shell.poll() is None
    clock.t += 0.6
    with caplog.at_level(logging.INFO, logger="herd_sim.controller_shell"):
        decision = shell.poll()
    assert decision is not None and decision.stamp_ns == 2 * DT_NS and np.array_equal(decision.force, [0.0, 1.0])
    warnings = [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(warnings) == 1 and "planner_timeout_s = 1.5 s" in warnings[0].getMessage()
    st = shell.episode_status
    assert (st["planner_source"], st["planner_fallbacks"], st["planner_timeouts"]) == ("fallback", 1, 1)
    assert ctrl.calls == [None]
    # The field comes late: kept, but the running episode stays in-process.
    assert shell.set_field(field("k1")) is None
    assert np.array_equal(state(shell, 2).force, [0.0, 1.0]) and ctrl.calls == [None]
    # The next episode on the same map and goal takes it at once.
    shell.set_episode({"scenario": "toy", "seed": "4", "episode": "1", "goal_radius": "10.0"})
    assert np.array_equal(state(shell, 3).force, [1.0, 0.0])
    st = shell.episode_status
    assert (st["planner_source"], st["planner_wait_s"], st["planner_fallbacks"], st["episode"]) == ("node", "0.000", 1, "1")
    assert shell.planner_counts == {"node": 1, "inprocess": 0, "fallback": 1}


def test_a_refused_field_is_a_fallback_warned_once(caplog):
    clock, ctrl = Clock(), FieldToy(refuse="other planner parameters: n_nodes = 400 (planner node) vs 500 (model)")
    shell = shell_for(ctrl, clock)
    shell.set_field(field("k1"))
    with caplog.at_level(logging.INFO, logger="herd_sim.controller_shell"):
        assert np.array_equal(state(shell, 0).force, [0.0, 1.0])
        shell.set_episode({"scenario": "toy", "seed": "4", "episode": "1", "goal_radius": "10.0"})
        assert np.array_equal(state(shell, 1).force, [0.0, 1.0])
    warnings = [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(warnings) == 1 and "n_nodes = 400 (planner node) vs 500 (model)" in warnings[0]
    assert shell.episode_status["planner_source"] == "fallback" and shell.episode_status["planner_fallbacks"] == 2
    assert shell.episode_status["planner_timeouts"] == 0
    assert ctrl.calls == ["k1", None, "k1", None]


def test_a_planner_error_for_this_map_and_goal_falls_back_without_waiting():
    clock, ctrl = Clock(), FieldToy()
    shell = shell_for(ctrl, clock)
    shell.set_field(field("k1", error="in_obstacle: goal inside an obstacle"))
    assert np.array_equal(state(shell, 0).force, [0.0, 1.0])
    assert "goal inside an obstacle" in shell.episode_status["planner_reason"]
    assert ctrl.calls == [None]


@pytest.mark.parametrize("mode,needs", [("inprocess", True), ("node", False)])
def test_in_process_mode_or_a_controller_without_need_never_waits(mode, needs):
    clock, ctrl = Clock(), FieldToy(needs=needs)
    shell = shell_for(ctrl, clock, planner=mode)
    assert np.array_equal(state(shell, 0).force, [0.0, 1.0])
    assert shell.episode_status["planner_source"] == "inprocess" and ctrl.calls == [None]


def test_a_zero_timeout_takes_a_field_already_there_or_plans_in_process_at_once():
    clock, ctrl = Clock(), FieldToy()
    shell = shell_for(ctrl, clock, timeout=0.0)
    assert np.array_equal(state(shell, 0).force, [0.0, 1.0])
    shell.set_field(field("k1"))
    shell.set_episode({"scenario": "toy", "seed": "4", "episode": "1", "goal_radius": "10.0"})
    assert np.array_equal(state(shell, 1).force, [1.0, 0.0])
    with pytest.raises(ValueError, match="planner"):
        ControllerShell(ctrl, planner="remote")
    with pytest.raises(ValueError, match="planner_timeout_s"):
        ControllerShell(ctrl, planner_timeout_s=-1.0)


def test_clouds_carry_named_columns_exactly_and_pair_by_key():
    pytest.importorskip("sensor_msgs.msg")
    rng = np.random.default_rng(0)
    cols = [("a", rng.normal(size=12)), ("n", rng.integers(-5, 10**6, 12).astype("<i4")),
            ("s", rng.integers(-3, 4, 12).astype("i1")), ("v", rng.integers(0, 2, 12).astype(bool))]
    cols[0][1][3] = np.nan
    cols[0][1][4] = np.inf
    msg = columns_cloud(cols, 3, 4, "key-1")
    assert (msg.height, msg.width, msg.point_step, msg.header.frame_id) == (3, 4, 14, "key-1")
    back = cloud_columns(msg)
    for name, col in cols:
        assert np.array_equal(back[name], col.astype(back[name].dtype), equal_nan=True), name
    assert back["a"].tobytes() == cols[0][1].tobytes()  # bit for bit
    asm = FieldAssembler()
    values = {kv.key: kv.value for kv in info_message({"key": "key-1", "raster": "r", "goal_x": "1.5",
                                                       "goal_y": repr(0.1 + 0.2)}).values}
    assert asm.add_cloud("lattice", msg) is None and asm.add_info(values) is None
    assert asm.add_cloud("explicit", columns_cloud([("i", np.arange(2, dtype="<i4"))], 1, 2, "key-1")) is None
    assert asm.add_cloud("chain", columns_cloud([("x", np.arange(3.0))], 1, 3, "key-0")) is None  # another field's
    got = asm.add_cloud("chain", columns_cloud([("x", np.arange(3.0))], 1, 3, "key-1"))
    assert got is not None and got.shapes["lattice"] == (3, 4) and got.goal[1] == 0.1 + 0.2 and got.error == ""
    assert np.array_equal(got.clouds["chain"]["x"], np.arange(3.0)) and set(got.clouds) == {"lattice", "chain", "explicit"}
    assert asm.add_cloud("chain", columns_cloud([("x", np.arange(3.0))], 1, 3, "key-1")) is None  # once per key
    with pytest.raises(ValueError, match="unknown planner field cloud"):
        asm.add_cloud("extra", msg)
    bad = columns_cloud(cols, 3, 4, "key-1")
    bad.width = 5
    with pytest.raises(ValueError, match="carries"):
        cloud_columns(bad)
    err = FieldAssembler().add_info({"key": "k", "raster": "r", "goal_x": "1.0", "goal_y": "2.0", "error": "why"})
    assert err is not None and err.error == "why"


def test_raster_keys_tell_rasters_apart():
    a = np.zeros((4, 5), dtype=bool)
    b = a.copy()
    b[1, 2] = True
    assert raster_key(a) == raster_key(a.astype(np.uint8)) != raster_key(b)
    assert raster_key(a, 1.0, (0.0, 0.0)) != raster_key(a, 1.0, (0.0, 1.0)) != raster_key(a, 2.0, (0.0, 1.0))


# -- episode boundaries by stamp and the kept raster (found by the soak, herd_sim.soak) ---------------

class CountingToy(FieldToy):
    def __init__(self):
        super().__init__()
        self.resets = 0

    def reset(self, world, cfg, seed):
        super().reset(world, cfg, seed)
        self.resets += 1


def test_the_previous_episodes_final_state_after_the_next_map_is_not_answered_and_starts_nothing():
    """The soak's duplicated controller/status: the next episode's map (stamped with its first
    state) was taken before the previous episode's final state, which then began an episode with
    the old goal (a spurious reset and a second status for the old episode)."""
    clock, ctrl = Clock(), CountingToy()
    shell = shell_for(ctrl, clock)
    shell.set_field(field("k1"))
    for k in range(3):
        assert state(shell, k) is not None
    assert ctrl.resets == 1
    status = shell.episode_status
    # the next episode's map and goal come before the final state (stamp 4 DT) of this one
    first_next = 5 * DT_NS
    shell.set_map(FreeSpace(np.zeros((50, 60), dtype=bool), 1.0, np.zeros(2)), first_next)
    shell.set_goal(GOAL + 1.0, first_next)
    assert state(shell, 3) is None  # the final state: not answered
    assert ctrl.resets == 1 and shell.episode_status is status and not shell.waiting
    # the next episode's first state begins it (its field is waited for, as always)
    shell.set_field(field("k2", goal=GOAL + 1.0))
    shell.set_episode({"scenario": "toy", "seed": "4", "episode": "1", "goal_radius": "10.0"})
    assert state(shell, 4) is not None and ctrl.resets == 2
    assert shell.episode_status["episode"] == "1" and ctrl.calls == ["k1", "k2"]


def test_an_episode_status_announcing_a_later_first_state_also_closes_the_old_episode():
    clock, ctrl = Clock(), CountingToy()
    shell = shell_for(ctrl, clock)
    shell.set_field(field("k1"))
    assert state(shell, 0) is not None
    shell.set_episode({"scenario": "toy", "seed": "4", "episode": "1", "goal_radius": "10.0",
                       "first_state_ns": str(3 * DT_NS)})
    assert state(shell, 1) is None and ctrl.resets == 1
    assert state(shell, 2) is not None and ctrl.resets == 2  # stamp 3 DT: the new episode's first


def test_a_map_with_the_current_raster_keeps_the_raster_model_and_its_roadmaps():
    clock, ctrl = Clock(), FieldToy()
    shell = shell_for(ctrl, clock)
    kept = shell.space
    built = kept.derived(("roadmap",), lambda: object())
    shell.set_map(FreeSpace(np.zeros((50, 60), dtype=bool), 1.0, np.zeros(2)), DT_NS)
    assert shell.space is kept and kept.derived(("roadmap",), lambda: object()) is built
    # another raster replaces it, and the old one lets go of what was derived from it
    other = np.zeros((50, 60), dtype=bool)
    other[10:20, 10:20] = True
    shell.set_map(FreeSpace(other, 1.0, np.zeros(2)), 2 * DT_NS)
    assert shell.space is not kept and "_derived" not in kept.__dict__
    assert kept.derived(("roadmap",), lambda: "rebuilt") == "rebuilt"


def test_a_first_state_before_the_rest_of_its_episodes_inputs_waits_for_them():
    """The soak's other duplicated controller/status: the next episode's map came, then its first
    state, and only then its goal and status: the first decision was made with the previous
    episode's goal (and status key), then the episode began again. Now the state is held and
    answered as soon as the last input is in."""
    clock, ctrl = Clock(), CountingToy()
    shell = shell_for(ctrl, clock)
    shell.set_field(field("k1"))
    shell.set_episode({"scenario": "toy", "seed": "3", "episode": "0", "goal_radius": "10.0", "first_state_ns": "0"})
    assert state(shell, 0) is not None and ctrl.resets == 1
    first = 2 * DT_NS  # episode 1's first state (state(shell, 1))
    new_goal = GOAL + 2.0
    shell.set_field(field("k2", goal=new_goal))
    assert shell.set_map(FreeSpace(np.zeros((50, 60), dtype=bool), 1.0, np.zeros(2)), first) is None
    assert state(shell, 1) is None and shell.waiting and ctrl.resets == 1  # goal and status still episode 0's
    assert shell.set_goal(new_goal, first) is None and shell.waiting
    decision = shell.set_episode({"scenario": "toy", "seed": "4", "episode": "1", "goal_radius": "10.0",
                                  "first_state_ns": str(first)})
    assert decision is not None and decision.stamp_ns == first and not shell.waiting
    assert ctrl.resets == 2 and shell.episode_status["episode"] == "1" and ctrl.calls == ["k1", "k2"]
    assert np.array_equal(shell.goal, new_goal)


def test_an_input_that_never_comes_holds_the_first_state_at_most_input_wait_s(caplog):
    from herd_sim.controller_shell import INPUT_WAIT_S

    clock, ctrl = Clock(), CountingToy()
    shell = shell_for(ctrl, clock)
    shell.set_field(field("k1"))
    shell.set_goal(GOAL, 0)
    assert state(shell, 0) is not None
    shell.set_map(FreeSpace(np.zeros((50, 60), dtype=bool), 1.0, np.zeros(2)), 2 * DT_NS)  # a goal never follows
    assert state(shell, 1) is None and shell.waiting
    clock.t += INPUT_WAIT_S / 2
    assert shell.poll() is None
    clock.t += INPUT_WAIT_S
    with caplog.at_level(logging.WARNING, logger="herd_sim.controller_shell"):
        decision = shell.poll()
    assert decision is not None and decision.stamp_ns == 2 * DT_NS and ctrl.resets == 2
    assert any("the previous episode's goal" in r.getMessage() for r in caplog.records)
