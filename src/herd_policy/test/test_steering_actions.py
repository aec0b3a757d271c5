"""Steering-point actions (issue 22): each action maps to its point on a ring about the flock,
snapping an action point returns its action, and the teacher executes its snapped point through
the complex rule's tracker."""

import numpy as np
import pytest

from herd_policy.expert import SnappedTargetRule
from herd_policy.render import flock_circle
from herd_policy.steering_actions import (SteeringActionParams, action_points, grid_distance, nearest_action,
                                          target_of)
from herd_sim.control import observe, run_episodes
from herd_sim.controllers import make_controller
from herd_sim.episode import HerdSim, make_episode
from herd_sim.params import SimConfig

SHEEP = np.array([[100.0, 120.0], [106.0, 118.0], [103.0, 112.0]])


def test_each_action_maps_to_its_point_on_the_ring():
    p = SteeringActionParams()
    assert (p.angles, p.radius_offsets, p.n_actions) == (16, (2.5, 6.0, 12.0, 20.0), 64)
    centre, radius = flock_circle(SHEEP)
    for a in range(p.n_actions):
        ring, k = divmod(a, p.angles)
        theta = k * 2.0 * np.pi / p.angles
        expected = centre + (radius + p.radius_offsets[ring]) * np.array([np.cos(theta), np.sin(theta)])
        np.testing.assert_allclose(target_of(a, SHEEP), expected, rtol=0, atol=1e-12)
    # action 0 = +x on the innermost ring, action 4 = +y (a quarter turn), action 16 = +x on ring 1
    np.testing.assert_allclose(target_of(0, SHEEP) - centre, [radius + 2.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(target_of(4, SHEEP) - centre, [0.0, radius + 2.5], atol=1e-12)
    np.testing.assert_allclose(target_of(16, SHEEP) - centre, [radius + 6.0, 0.0], atol=1e-12)


def test_snapping_an_action_point_returns_that_action_exactly():
    rng = np.random.default_rng(1)
    for params in (SteeringActionParams(), SteeringActionParams(angles=7, radius_offsets=(1.0, 30.0),
                                                                angle_offset_deg=10.0)):
        for _ in range(5):
            sheep = rng.uniform(20, 230, size=(1, 2)) + rng.normal(0, 6, size=(4, 2))
            for a in range(params.n_actions):
                assert nearest_action(target_of(a, sheep, params), sheep, params) == a
        batch = rng.uniform(20, 230, size=(6, 1, 2)) + rng.normal(0, 6, size=(6, 3, 2))
        acts = rng.integers(0, params.n_actions, size=6)
        assert nearest_action(target_of(acts, batch, params), batch, params).tolist() == acts.tolist()


def test_snapping_picks_the_nearest_point():
    p = SteeringActionParams()
    centre, radius = flock_circle(SHEEP)
    # 30 deg off +x (between directions 1 and 2, nearer 1 at 22.5), between rings 2 and 3 (nearer 2)
    t = centre + (radius + 13.0) * np.array([np.cos(np.radians(25.0)), np.sin(np.radians(25.0))])
    pts = action_points(SHEEP, p)
    best = int(np.argmin(np.hypot(*(pts - t).T)))
    assert nearest_action(t, SHEEP, p) == best == 2 * 16 + 1


def test_grid_distance_wraps_the_angle():
    dr, dk = grid_distance(np.array([0, 15, 16, 63, 8]), np.array([15, 0, 1, 0, 0]))
    assert dr.tolist() == [0, 0, 1, 3, 0] and dk.tolist() == [1, 1, 1, 1, 8]


@pytest.mark.parametrize("bad", [dict(angles=0), dict(angles=2.5), dict(radius_offsets=()),
                                 dict(radius_offsets=(3.0, 2.0)), dict(radius_offsets=(0.0, 2.0)),
                                 dict(radius_offsets=(1.0, float("inf"))), dict(angle_offset_deg=float("nan"))])
def test_bad_parameters_raise(bad):
    with pytest.raises(ValueError):
        SteeringActionParams(**bad)


def test_out_of_range_actions_raise():
    with pytest.raises(ValueError):
        target_of(64, SHEEP)
    with pytest.raises(ValueError):
        target_of(np.array([0.5]), SHEEP[None])


def test_the_teacher_tracks_its_snapped_point():
    """Each decision: label = the snapped rule target, force = the tracker's force for that point."""
    cfg = SimConfig()
    spec = make_episode("filter-0", 11, cfg)
    sim = HerdSim([spec], cfg)
    teacher = make_controller("snapped-target-complex")
    assert isinstance(teacher, SnappedTargetRule) and teacher.name == "snapped-target-complex"
    shadow = make_controller("complex-steering")  # the same rule, planning alongside
    teacher.reset(spec.scene.world, cfg, spec.seed)
    shadow.reset(spec.scene.world, cfg, spec.seed)
    for _ in range(40):
        obs = observe(sim, 0)
        force = teacher.act(obs)
        target = shadow.steering_target(obs)
        assert teacher.last_action == nearest_action(target, obs.sheep_pos, teacher.actions)
        np.testing.assert_array_equal(force, shadow.track(obs, target_of(teacher.last_action, obs.sheep_pos)))
        sim.step(force[None])
    assert teacher.decisions == 40 and 0 <= teacher.label_changes < 40


def test_the_teacher_still_herds():
    cfg = SimConfig().replace(episode={"max_steps": 5000})
    results, _ = run_episodes([make_episode("filter-1", s, cfg) for s in range(2_000_000, 2_000_004)],
                              lambda: make_controller("snapped-target-complex"), cfg)
    assert sum(r.success for r in results) >= 3


def test_the_group_anchored_teacher_rings_the_pushed_group():
    cfg = SimConfig()
    spec = make_episode("filter-1", 2_000_008, cfg)
    sim = HerdSim([spec], cfg)
    teacher = make_controller("snapped-target-complex-group")
    assert teacher.name == "snapped-target-complex-group" and teacher.anchor == "group"
    teacher.reset(spec.scene.world, cfg, spec.seed)
    for _ in range(30):
        obs = observe(sim, 0)
        force = teacher.act(obs)
        members = teacher.rule.group.members
        np.testing.assert_array_equal(teacher.anchor_sheep, obs.sheep_pos[members])
        assert teacher.last_action == nearest_action(teacher.rule.target, obs.sheep_pos[members])
        sim.step(force[None])
    with pytest.raises(ValueError):
        SnappedTargetRule(anchor="goal")


def test_a_heading_turns_every_action_point_about_the_flock_centre():
    p = SteeringActionParams()
    centre, _ = flock_circle(SHEEP)
    h = 0.7
    rot = np.array([[np.cos(h), -np.sin(h)], [np.sin(h), np.cos(h)]])
    for a in range(p.n_actions):
        np.testing.assert_allclose(target_of(a, SHEEP, p, heading=h) - centre, rot @ (target_of(a, SHEEP, p) - centre),
                                   rtol=0, atol=1e-9)
    assert np.array_equal(action_points(SHEEP, p, heading=0.0), action_points(SHEEP, p))  # 0 = the world frame
    # a quarter turn: direction 0 points along +y, i.e. world action 4's point
    np.testing.assert_allclose(target_of(0, SHEEP, p, heading=np.pi / 2), target_of(4, SHEEP, p), atol=1e-9)
    rng = np.random.default_rng(2)
    batch = rng.uniform(20, 230, size=(6, 1, 2)) + rng.normal(0, 6, size=(6, 3, 2))
    headings = rng.uniform(-np.pi, np.pi, size=6)
    acts = rng.integers(0, p.n_actions, size=6)
    pts = target_of(acts, batch, p, heading=headings)
    for k in range(6):
        np.testing.assert_array_equal(pts[k], target_of(int(acts[k]), batch[k], p, heading=headings[k]))
    assert nearest_action(pts, batch, p, heading=headings).tolist() == acts.tolist()
