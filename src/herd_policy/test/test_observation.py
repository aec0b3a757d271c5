"""One observation pipeline: training and deployment see the same frames and sub-goals."""

import numpy as np

from herd_policy.controller import DQNController
from herd_policy.env import EnvConfig, HerdVecEnv
from herd_policy.observation import Observer, map_raster
from herd_sim import messages as m
from herd_sim.controller_shell import ControllerShell
from herd_sim.episode import make_episode
from herd_sim.params import SimConfig
from herd_sim.worldmodel import FreeSpace, MapWorld

DECISIONS = 40


class _Messages:
    """What the policy node hears, turned into shell calls the way herd_sim.controller_node does."""

    def __init__(self, shell: ControllerShell, cfg: SimConfig):
        self.shell, self.dt = shell, cfg.world.dt

    def episode(self, world, spec, cfg: SimConfig) -> None:
        stamp = m.sim_time(0, self.dt)
        blocked, resolution, origin = m.grid_to_array(m.occupancy_grid(world, stamp))  # _on_map
        self.shell.set_map(FreeSpace(blocked.astype(bool), resolution, origin))
        goal = m.point_stamped(world.goal, stamp)  # _on_goal
        self.shell.set_goal((goal.point.x, goal.point.y))
        self.shell.set_episode(m.status_values(m.episode_status({  # _on_episode
            "scenario": spec.scene.kind, "seed": spec.seed, "episode": 0, "status": "running",
            "goal_radius": world.goal_radius, "dt": self.dt, "frame_skip": cfg.episode.frame_skip})))

    def state(self, step: int, sheep_pos, sheep_vel, dog_pos, dog_vel):
        stamp = m.sim_time(step, self.dt)
        pos, vel = m.sheep_from_cloud(m.sheep_state_cloud(sheep_pos, sheep_vel, stamp))  # _on_sheep_state
        assert self.shell.sheep(m.time_ns(stamp), pos, vel) is None
        odom = m.shepherd_odometry(dog_pos, dog_vel, stamp)  # _on_odom
        p, v = odom.pose.pose.position, odom.twist.twist.linear
        return self.shell.shepherd(m.time_ns(odom.header.stamp), (p.x, p.y), (v.x, v.y))


def _drive(env: HerdVecEnv) -> np.ndarray:
    """The action toward a point 15 px behind the flock, seen from its sub-goal (moves the flock,
    unlike an untrained network, so that the sub-goal changes along the episode)."""
    s = env.sim.state
    centre = s.sheep_pos[0].mean(axis=0)
    away = centre - env.subgoal[0]
    d = centre + 15.0 * away / max(float(np.hypot(*away)), 1e-9) - s.shepherd_pos[0]
    return np.array([int(round(np.degrees(np.arctan2(d[1], d[0])) / 45.0)) % 8])


def test_training_and_the_deployed_controller_observe_identically(tiny_model):
    """One seeded filter-1 episode: at every decision the trainer's environment (n_envs=1, on the
    exact World) and the DQN controller (a tiny untrained network) behind the shell, on a MapWorld
    rebuilt from the map OccupancyGrid, have the same frame, frame stack, sub-goal and geodesic
    distance, bit for bit. The environment is driven by a fixed rule of the state."""
    cfg = SimConfig()
    env = HerdVecEnv(1, cfg, EnvConfig(scenarios=("filter-1",)), seed=7)
    spec = env.sim.episodes[0]
    world = spec.scene.world
    ctrl = DQNController(str(tiny_model))
    shell = ControllerShell(ctrl, cfg, seed=99, velocity_source="state")
    node = _Messages(shell, cfg)
    node.episode(world, spec, cfg)
    subgoals, geodesics = set(), []
    for k in range(DECISIONS):
        s = env.sim.state
        decision = node.state(int(env.sim.steps[0]), s.sheep_pos[0], s.sheep_vel[0], s.shepherd_pos[0],
                              s.shepherd_vel[0])
        assert decision is not None
        assert isinstance(ctrl.world, MapWorld) and shell.resets == 1
        expected = env.observation()[0]
        assert ctrl.last_frame.dtype == np.uint8 and np.array_equal(ctrl.last_frame, expected[-1]), k
        assert np.array_equal(ctrl.stack.observation()[0], expected), k
        assert np.array_equal(ctrl.subgoal, env.subgoal[0]), (k, ctrl.subgoal, env.subgoal[0])
        assert np.array_equal(decision.subgoal, env.subgoal[0]), k
        assert ctrl.last_geodesic == env.geo[0], k
        subgoals.add(tuple(env.subgoal[0]))
        geodesics.append(env.geo[0])
        _, _, term, trunc, _ = env.step(_drive(env))
        assert not (term[0] or trunc[0]), f"the episode ended after {k + 1} decisions: pick another seed"
    # The flock moved toward the goal and the sub-goal with it: the comparison is not vacuous.
    assert len(subgoals) > 10 and geodesics[-1] < geodesics[0] - 50.0, (len(subgoals), geodesics[0], geodesics[-1])


def test_a_world_and_the_map_world_of_its_grid_share_one_raster():
    """Same raster contents = one static layer and one planner, whatever object carries them;
    worlds with the same obstacles (filter-0 and filter-1) share them too."""
    cfg = SimConfig()
    world = make_episode("filter-0", 1, cfg).scene.world
    other = make_episode("filter-1", 1, cfg).scene.world
    blocked, resolution, origin = m.grid_to_array(m.occupancy_grid(world, m.sim_time(0, 0.05)))
    mapworld = MapWorld(FreeSpace(blocked.astype(bool), resolution, origin), world.goal, world.goal_radius)
    assert map_raster(mapworld) is map_raster(world) is map_raster(other)
    obs = Observer(EnvConfig().planner)
    assert obs.planner(mapworld) is obs.planner(world)


def test_a_batch_observes_like_its_environments_one_by_one():
    cfg = SimConfig()
    specs = [make_episode("filter-0", 2, cfg), make_episode("filter-1", 3, cfg), make_episode("filter-0", 4, cfg)]
    worlds = [e.scene.world for e in specs]
    dog = np.concatenate([e.initial.shepherd_pos for e in specs])
    sheep = np.concatenate([e.initial.sheep_pos for e in specs])
    obs = Observer(EnvConfig().planner, "pixels")
    batch = obs.observe(worlds, dog, sheep)
    assert batch.frames.shape == (3, 84, 84) and np.all(np.isfinite(batch.geodesic))
    for k in range(3):
        one = obs.observe(worlds[k:k + 1], dog[k:k + 1], sheep[k:k + 1])
        assert np.array_equal(one.frames[0], batch.frames[k])
        assert np.array_equal(one.subgoal[0], batch.subgoal[k]) and one.geodesic[0] == batch.geodesic[k]
