"""The flock physics, as a specification: each test is one property of the boids model."""

import numpy as np
import pytest

from herd_sim.dynamics import Behavior, DistanceFields, FlockState, clip_force, step
from herd_sim.params import SimConfig
from herd_sim.world import World

CFG = SimConfig()
OPEN = World(250.0, 250.0, (), (200.0, 200.0), 25.0)
BOX = World(250.0, 250.0, ([(100, 100), (150, 100), (150, 150), (100, 150)],), (20.0, 20.0), 25.0)


def behavior(b=1, sep=1.0, ali=3.0, coh=5.0, fear=15.0):
    return Behavior(np.full(b, sep), np.full(b, ali), np.full(b, coh), np.full(b, fear))


def fields(world, b=1):
    return DistanceFields.for_worlds([world] * b)


def state(sheep, shepherd=(0.0, 0.0), sheep_vel=None, shepherd_vel=(0.0, 0.0)):
    sheep = np.asarray(sheep, dtype=float)[None]
    vel = np.zeros_like(sheep) if sheep_vel is None else np.asarray(sheep_vel, dtype=float)[None]
    return FlockState(sheep, vel, np.asarray(shepherd, dtype=float)[None], np.asarray(shepherd_vel, dtype=float)[None])


def run(s, world=OPEN, steps=1, force=(0.0, 0.0), beh=None):
    f = fields(world)
    beh = beh or behavior()
    for _ in range(steps):
        s = step(s, np.asarray(force, dtype=float)[None], beh, f, CFG)
    return s


def test_sheep_flees_a_nearby_shepherd():
    s = run(state([[100.0, 100.0]], shepherd=(90.0, 100.0)), steps=20)
    assert s.sheep_pos[0, 0, 0] > 100.5  # pushed away along +x
    assert abs(s.sheep_pos[0, 0, 1] - 100.0) < 1e-9


def test_shepherd_outside_view_radius_is_ignored():
    s = run(state([[100.0, 100.0]], shepherd=(70.0, 100.0)), steps=20)
    np.testing.assert_allclose(s.sheep_pos[0, 0], [100.0, 100.0])


def test_cohesion_pulls_a_separated_sheep_back():
    sheep = [[100.0, 100.0], [104.0, 100.0], [100.0, 104.0], [122.0, 102.0]]
    s0 = state(sheep)
    s = run(s0, steps=60, beh=behavior(sep=0.0, ali=0.0))
    far_before = np.linalg.norm(s0.sheep_pos[0, 3] - s0.sheep_pos[0, :3].mean(0))
    far_after = np.linalg.norm(s.sheep_pos[0, 3] - s.sheep_pos[0, :3].mean(0))
    assert far_after < far_before - 3.0


def test_separation_keeps_sheep_apart():
    s = run(state([[100.0, 100.0], [101.0, 100.0]]), steps=100, beh=behavior(ali=0.0, coh=0.0))
    assert np.linalg.norm(s.sheep_pos[0, 0] - s.sheep_pos[0, 1]) > 5.0


def test_separation_and_cohesion_balance_at_a_spacing():
    # Two sheep: sep w = 1 - x and coh 5 x with x = d^2/R^2 balance at x = 1/6 (d ~ 10 px).
    s = run(state([[100.0, 100.0], [118.0, 100.0]]), steps=1500, beh=behavior(ali=0.0))
    d = np.linalg.norm(s.sheep_pos[0, 0] - s.sheep_pos[0, 1])
    assert d == pytest.approx(25.0 / np.sqrt(6.0), abs=0.5)


def test_speed_cap_holds_under_maximal_fear():
    s = state([[100.0, 100.0]], shepherd=(99.0, 100.0))
    f = fields(OPEN)
    for _ in range(200):
        s = step(s, np.zeros((1, 2)), behavior(fear=1000.0), f, CFG)
        assert np.linalg.norm(s.sheep_vel[0, 0]) <= CFG.sheep.max_speed + 1e-9


def test_fear_claims_the_budget_first():
    # With fear saturating max_force, cohesion adds nothing: the lone sheep's neighbour is ignored.
    cfg = CFG
    beh = behavior(fear=1e6)
    from herd_sim.dynamics import sheep_forces

    s = state([[100.0, 100.0], [100.0, 120.0]], shepherd=(95.0, 100.0))
    force = sheep_forces(s, beh, fields(OPEN), cfg)[0, 0]
    np.testing.assert_allclose(force, [cfg.sheep.max_force, 0.0], atol=1e-9)


def test_shepherd_reaches_terminal_speed_of_force_over_damping():
    s = state([[10.0, 10.0]], shepherd=(20.0, 125.0))
    s = run(s, steps=40, force=(15.0, 0.0))
    expected = 15.0 / CFG.shepherd.damping * CFG.world.px_per_m  # 15 m/s = 75 px/s
    assert s.shepherd_vel[0, 0] == pytest.approx(expected, rel=1e-3)


def test_oversized_forces_are_scaled_to_the_maximum():
    out = clip_force(np.array([[30.0, 40.0], [3.0, 4.0]]), 15.0)
    np.testing.assert_allclose(out, [[9.0, 12.0], [3.0, 4.0]])


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_forces_are_rejected(bad):
    with pytest.raises(ValueError, match="finite"):
        step(state([[50.0, 50.0]]), np.array([[bad, 0.0]]), behavior(), fields(OPEN), CFG)


def test_no_agent_ends_inside_an_obstacle_or_outside_the_world():
    rng = np.random.default_rng(0)
    world = BOX
    sheep = np.array([[90.0, 125.0], [125.0, 160.0], [160.0, 125.0], [125.0, 90.0], [3.0, 3.0], [247.0, 200.0]])
    vel = rng.normal(0, 12.0, size=sheep.shape)
    s = state(sheep, shepherd=(125.0, 95.0), sheep_vel=vel)
    f = fields(world)
    for k in range(600):
        # The shepherd rams the box and the walls at full speed from changing directions.
        angle = k * 0.05
        force = 15.0 * np.array([[np.cos(angle), np.sin(angle)]])
        s = step(s, force, behavior(fear=40.0), f, CFG)
        agents = np.concatenate([s.sheep_pos[0], s.shepherd_pos])
        assert not world.inside_obstacle(agents).any(), k
        assert np.all((agents > 0.0) & (agents < 250.0)), k


def test_obstacle_contact_reflects_with_restitution():
    # A sheep driven into the box's left face bounces back with a small velocity.
    s = state([[98.5, 125.0]], sheep_vel=[[12.5, 0.0]])
    s = run(s, world=BOX, steps=1, beh=behavior(fear=0.0))
    assert s.sheep_pos[0, 0, 0] < 100.0
    assert -0.1 * 12.5 - 1.0 < s.sheep_vel[0, 0, 0] <= 0.0


def test_heading_ray_obstacle_force_turns_a_sheep_before_the_wall():
    from herd_sim.dynamics import sheep_forces

    s = state([[90.0, 125.0]], sheep_vel=[[10.0, 0.0]])
    f = sheep_forces(s, behavior(fear=0.0), fields(BOX), CFG)[0, 0]
    damping = -CFG.sheep.damping * 10.0 / CFG.world.px_per_m
    # First hit 10 px ahead on the face with normal -x: k_obs (1 - 10/25) = 6 force units.
    assert f[0] - damping == pytest.approx(-CFG.sheep.obstacle * (1 - 10.0 / 25.0), abs=0.3)


def test_batched_equals_single_bit_for_bit():
    rng = np.random.default_rng(3)
    b = 5
    sheep = rng.uniform(60, 190, size=(b, 4, 2))
    sheep[:, :, 0] = np.where((sheep[:, :, 0] > 95) & (sheep[:, :, 0] < 155), 60.0, sheep[:, :, 0])
    dog = rng.uniform(60, 190, size=(b, 2))
    dog[:, 0] = 40.0
    beh = Behavior(rng.uniform(0.5, 1.5, b), rng.uniform(2, 4, b), rng.uniform(3, 7, b), rng.uniform(13, 17, b))
    batched = FlockState(sheep.copy(), np.zeros_like(sheep), dog.copy(), np.zeros((b, 2)))
    singles = [FlockState(sheep[i:i + 1].copy(), np.zeros((1, 4, 2)), dog[i:i + 1].copy(), np.zeros((1, 2)))
               for i in range(b)]
    fb = DistanceFields.for_worlds([BOX] * b)
    f1 = DistanceFields.for_worlds([BOX])
    forces = rng.uniform(-15, 15, size=(300, b, 2))
    for t in range(300):
        batched = step(batched, forces[t], beh, fb, CFG)
        for i in range(b):
            bi = Behavior(*(np.array([getattr(beh, k)[i]]) for k in ("separation", "alignment", "cohesion", "fear")))
            singles[i] = step(singles[i], forces[t, i:i + 1], bi, f1, CFG)
    for i in range(b):
        assert np.array_equal(batched.sheep_pos[i], singles[i].sheep_pos[0])
        assert np.array_equal(batched.sheep_vel[i], singles[i].sheep_vel[0])
        assert np.array_equal(batched.shepherd_pos[i], singles[i].shepherd_pos[0])


def _large_flock_states(n, b, rng):
    """Flocks of ``n`` sheep in ``b`` environments with the kernel's edge cases: two coincident
    sheep, sheep at rest, equal headings, and sheep beyond each other's view."""
    sheep = 125.0 + rng.normal(0.0, 12.0, size=(b, n, 2))
    sheep[:, 1] = sheep[:, 0]  # coincident
    sheep[:, -1] += 60.0  # out of view of most
    vel = rng.normal(0.0, 4.0, size=(b, n, 2))
    vel[:, 2] = 0.0  # at rest
    vel[:, 4] = vel[:, 3]  # same heading
    dog = 125.0 + rng.normal(0.0, 20.0, size=(b, 2))
    return FlockState(sheep, vel, dog, np.zeros((b, 2)))


@pytest.mark.parametrize("n", [8, 15, 30])
def test_the_compiled_pair_pass_equals_the_numpy_pairs_bit_for_bit(n, monkeypatch):
    """Large flocks take herd_sim.pair_kernel (numba); its forces and trajectories are the numpy path's."""
    from herd_sim import pair_kernel

    if not pair_kernel.AVAILABLE:
        pytest.skip("numba is not installed")
    from herd_sim.dynamics import sheep_forces

    rng = np.random.default_rng(n)
    b = 7
    beh = Behavior(rng.uniform(0.5, 1.5, b), rng.uniform(2, 4, b), rng.uniform(3, 7, b), rng.uniform(13, 17, b))
    f = DistanceFields.for_worlds([BOX] * b)
    start = _large_flock_states(n, b, rng)
    forces = rng.uniform(-15, 15, size=(60, b, 2))

    def trajectory():
        s, out = start.copy(), [sheep_forces(start, beh, f, CFG)]
        for t in range(60):
            s = step(s, forces[t], beh, f, CFG)
            out += [s.sheep_pos, s.sheep_vel]
        return out

    compiled = trajectory()
    monkeypatch.setattr(pair_kernel, "AVAILABLE", False)
    numpy_path = trajectory()
    for a, c in zip(compiled, numpy_path):
        assert np.array_equal(a, c) and np.array_equal(np.signbit(a), np.signbit(c))
