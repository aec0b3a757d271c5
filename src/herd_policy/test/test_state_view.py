"""The compact state and the milestone frame (herd_policy.state_view), the teacher in that frame
(herd_policy.expert.SnappedTargetRule, frame milestone) and the state realizability measurement
on a tiny fixture (herd_policy.state_realizability)."""

import json
import math

import numpy as np
import pytest

from herd_policy.expert import SnappedTargetRule
from herd_policy.render import flock_circle
from herd_policy.state_realizability import StateRealizabilityConfig, main, measure
from herd_policy.state_view import StateViewParams, frame_of, state_dim, state_vector
from herd_policy.steering_actions import SteeringActionParams, nearest_action, target_of
from herd_sim.control import Observation, observe
from herd_sim.episode import HerdSim, make_episode
from herd_sim.params import SimConfig
from herd_sim.worldmodel import FreeSpace

SHEEP = np.array([[100.0, 120.0], [106.0, 118.0], [103.0, 112.0]])


class StraightRoadmap:
    """Milestones on the straight line to the goal (an open world)."""

    def milestones(self, point, goal, distance):
        d = goal - point
        u = d / np.hypot(*d)
        return point + distance * u, point + 2 * distance * u


def _obs(goal=(400.0, 520.0)):
    return Observation(SHEEP, np.tile([1.0, 2.0], (3, 1)), np.array([80.0, 100.0]), np.array([0.5, -0.5]),
                       np.array(goal), 20.0, 0)


def test_the_milestone_frame_points_its_heading_at_m1_and_the_world_frame_has_none():
    obs = _obs()
    f = frame_of(obs.sheep_pos, obs.goal, StraightRoadmap(), 25.0, "milestone")
    centre, radius = flock_circle(SHEEP)
    d = obs.goal - centre
    assert f.heading == pytest.approx(math.atan2(d[1], d[0]), abs=1e-12)
    np.testing.assert_array_equal(f.centre, centre)
    assert f.radius == pytest.approx(float(radius))
    assert frame_of(obs.sheep_pos, obs.goal, StraightRoadmap(), 25.0, "world").heading == 0.0
    with pytest.raises(ValueError, match="frame must be one of"):
        frame_of(obs.sheep_pos, obs.goal, StraightRoadmap(), 25.0, "goal")


def test_the_state_vector_says_where_everything_is_in_the_frame():
    obs = _obs()
    space = FreeSpace(np.zeros((1400, 1400), dtype=bool), 1.0, np.array([-400.0, -400.0]))  # far from every border
    actions = SteeringActionParams()
    p = StateViewParams()
    f = frame_of(obs.sheep_pos, obs.goal, StraightRoadmap(), 25.0, "milestone")
    v = state_vector(obs, f, space, actions, p)
    assert v.dtype == np.float32 and v.shape == (state_dim(3, actions),) == (91,)
    n = 3
    m1 = v[4 * n + 1 + 6: 4 * n + 1 + 8]
    np.testing.assert_allclose(m1, [25.0 / p.position_scale, 0.0], atol=1e-6)  # M1 straight ahead
    goal = v[4 * n + 1 + 10: 4 * n + 1 + 12]
    np.testing.assert_allclose(goal, [p.goal_clip / p.position_scale, 0.0], atol=1e-5)  # far goal clipped, ahead
    assert np.all(v[-(actions.n_actions + 2):] == 1.0)  # open world: every clearance at the cap
    w = state_vector(obs, frame_of(obs.sheep_pos, obs.goal, StraightRoadmap(), 25.0, "world"), space, actions, p)
    np.testing.assert_allclose(w[:2 * n], ((SHEEP - SHEEP.mean(0)) / p.position_scale).ravel(), atol=1e-6)
    # the same scene turned about the world's middle: the milestone-frame vector does not change
    # (open world: the clearances stay at the cap)
    rot = np.array([[math.cos(1.1), math.sin(1.1)], [-math.sin(1.1), math.cos(1.1)]])
    turn = lambda a: np.asarray(a) @ rot  # noqa: E731
    about = lambda a: (np.asarray(a) - 300.0) @ rot + 300.0  # noqa: E731
    turned = Observation(about(SHEEP), turn(obs.sheep_vel), about(obs.shepherd_pos), turn(obs.shepherd_vel),
                         about(obs.goal), 20.0, 0)
    tf = frame_of(turned.sheep_pos, turned.goal, StraightRoadmap(), 25.0, "milestone")
    np.testing.assert_allclose(state_vector(turned, tf, space, actions, p), v, atol=1e-5)
    with pytest.raises(ValueError, match="position_scale"):
        StateViewParams(position_scale=0.0)


def test_the_teacher_in_the_milestone_frame_snaps_and_tracks_in_that_frame():
    cfg = SimConfig()
    spec = make_episode("filter-0", 3, cfg)
    sim = HerdSim([spec], cfg)
    teacher = SnappedTargetRule("complex-steering", frame="milestone", stop_turn_memory=False)
    assert teacher.name == "snapped-target-complex-milestone"
    teacher.reset(spec.scene.world, cfg, spec.seed)
    behind, drives = 0, 0
    for _ in range(60):
        obs = observe(sim, 0)
        label = teacher.rule_action(obs)
        h = teacher.heading_of(obs)
        f = frame_of(obs.sheep_pos, obs.goal, teacher.rule.roadmap, teacher.rule.params.milestone_distance)
        assert h == f.heading
        assert label == nearest_action(teacher.rule.target, obs.sheep_pos, teacher.actions, h)
        force = teacher.track(obs, label)
        if teacher.rule.mode == "drive":
            drives += 1
            behind += abs(label % 16 - 8) <= 1  # straight behind the flock on its path: angle 8 of 16
        np.testing.assert_array_equal(force, teacher.rule.track(obs, target_of(label, obs.sheep_pos, teacher.actions, h)))
        sim.step(force[None])
    assert drives > 10 and behind / drives > 0.8, (behind, drives)
    with pytest.raises(ValueError, match="frame must be one of"):
        SnappedTargetRule("complex-steering", frame="goal")


def test_the_state_realizability_measurement_runs_end_to_end_on_a_tiny_fixture(tmp_path):
    sc = StateRealizabilityConfig(train_decisions=200, heldout_decisions=60, eval_episodes=1, dagger_rounds=1,
                                  dagger_decisions=60, epochs=2, dagger_epochs=1, hidden=16, envs=4, max_steps=60)
    s = measure(sc, tmp_path, log=lambda m: None)
    assert [r["round"] for r in s["rounds"]] == [0, 1]
    r1 = s["rounds"][1]
    assert r1["rows"] >= 260 and 0.0 <= r1["heldout"]["exact"] <= r1["heldout"]["neighbour"] <= 1.0
    assert set(r1["closed_loop"]) == {"filter-0", "filter-1", "own_states"}
    assert s["teacher"]["filter-0"]["episodes"] == 1
    assert (tmp_path / "clone_round1.pt").is_file() and (tmp_path / "summary.md").is_file()
    assert json.loads((tmp_path / "summary.json").read_text())["config"]["frame"] == "milestone"
    with pytest.raises(ValueError, match="frame must be one of"):
        StateRealizabilityConfig(frame="goal")
    assert main(["--frame", "milestone", "--epochs", "0"]) == 2
    # a saved clone evaluates alone; a file that is not one is a clear error
    assert main(["--evaluate", str(tmp_path / "clone_round1.pt"), "--eval-episodes", "1", "--max-steps", "30",
                 "--no-teacher-eval"]) == 0
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a clone")
    assert main(["--evaluate", str(bad)]) == 2


def test_the_state_mlp_controller_acts_as_the_measurements_closed_loop(tiny_state_clone):
    """``evaluate --controller state-mlp --model CLONE`` reproduces ``state_realizability
    --evaluate CLONE``: the same episodes, step for step."""
    from herd_policy.state_policy import StateMLPController
    from herd_policy.state_realizability import load_student, run
    from herd_sim.control import run_batch
    from herd_sim.controllers import available

    assert "state-mlp" in available()
    sc = StateRealizabilityConfig(max_steps=120, envs=4)
    cfg = sc.sim_config()
    episodes = [make_episode(k, 2_000_000 + j, cfg) for k in sc.scenarios for j in range(2)]
    net, frame = load_student(tiny_state_clone)
    assert frame == "milestone"
    _, _, measured = run(episodes, cfg, sc, net=net)
    results, _ = run_batch(episodes, [StateMLPController(model=str(tiny_state_clone)) for _ in episodes], cfg)
    assert sorted((r["scenario"], r["seed"], r["status"], r["steps"]) for r in measured) == \
        sorted((r.scenario, r.seed, r.status, r.steps) for r in results)
    with pytest.raises(ValueError, match="model file not found"):
        StateMLPController(model="/nonexistent/clone.pt")
    shipped = StateMLPController()  # the shipped clone, from the installed share folder
    assert shipped.model_path.name == "state-mlp-milestone-r12.pt" and shipped.frame == "milestone"
