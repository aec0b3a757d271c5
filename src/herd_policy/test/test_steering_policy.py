"""Steering-point actions in the product: the training environment, the model file, the DQN
controller, the demonstrations and the export of realizability clones.

A steering-point action names a point on a ring about the flock circle
(``herd_policy.steering_actions``); whoever acts on it (the environment, the deployed controller)
turns it into a force with the complex rule's own tracker, ``complex-steering``'s
``track(obs, target_of(action, sheep, params))``, with one tracker per environment reset on
every episode's world. The tests compare against independent trackers and renderers made here,
bit for bit, so that training, deployment and the teacher execute a point identically.
"""

import numpy as np
import pytest
import torch

from herd_policy.controller import DQNController
from herd_policy.demos import DemoConfig, ExpertLabeller
from herd_policy.env import EnvConfig, HerdEnv, HerdVecEnv
from herd_policy.expert import SnappedTargetRule
from herd_policy.model import ModelError, load_model, save_model
from herd_policy.network import QNetwork
from herd_policy.observation import Observer
from herd_policy.render import SHEEP, SHEPHERD, render_batch
from herd_policy.steering_actions import SteeringActionParams, target_of
from herd_policy.steering_executor import SteeringExecutor
from herd_sim.control import observe, run_episodes
from herd_sim.controllers import make_controller
from herd_sim.episode import HerdSim, flock_centre, make_episode
from herd_sim.params import SimConfig

SIM = SimConfig().replace(episode={"max_steps": 100})
"""No violations: an episode runs its 20 decisions, so a sequence of actions stays in one episode."""
SHORT = SimConfig().replace(episode={"violations": True, "max_steps": 40})
"""8 decisions per episode at most: auto-resets within a few steps."""
STEER = EnvConfig(action_space="steering", view_centre="flock")
PARAMS = SteeringActionParams()


def _tracker(spec, cfg):
    """A fresh complex-steering tracker on ``spec``'s episode (what the executor must match)."""
    t = make_controller("complex-steering")
    t.reset(spec.scene.world, cfg, spec.seed)
    return t


def _spy_sim_step(env):
    """Record the forces ``env`` hands its simulator (the forces actually applied)."""
    applied = []
    step = env.sim.step

    def spy(force):
        applied.append(np.array(force, dtype=np.float64, copy=True))
        return step(force)

    env.sim.step = spy
    return applied


# -- 1. the environment executes a point exactly as the tracker does -------------------------------
def test_the_force_of_a_steering_action_is_the_trackers_force_to_its_point():
    env = HerdVecEnv(2, SIM, STEER, seed=3)
    assert env.executor is not None and len(env.executor.trackers) == 2
    assert np.isnan(env.executor.targets).all()  # nothing steered to yet
    shadows = [_tracker(env.sim.episodes[i], SIM) for i in range(2)]
    applied = _spy_sim_step(env)
    schedule = [(0, 63), (17, 40), (33, 5), (63, 0), (8, 24), (47, 47)]
    for k, actions in enumerate(schedule):
        obs = [observe(env.sim, i) for i in range(2)]
        targets = [target_of(a, o.sheep_pos, PARAMS) for a, o in zip(actions, obs)]
        expected = np.stack([s.track(o, t) for s, o, t in zip(shadows, obs, targets)])
        _, _, term, trunc, infos = env.step(np.array(actions))
        assert not (term.any() or trunc.any()), "the sequence must stay within one episode per env"
        np.testing.assert_array_equal(applied[k], expected)
        np.testing.assert_array_equal(env.executor.targets, np.stack(targets))
        assert np.all(np.isfinite(applied[k])) and np.any(applied[k] != 0.0)
    # different points, different forces: the action is not ignored
    assert len({tuple(f[0]) for f in applied}) == len(schedule)


def test_the_target_of_an_action_is_its_ring_point_about_the_flock_circle():
    """Action a = ring * angles + k lies at distance R + radius_offsets[ring] from the flock
    centre, at world angle k * 360 / angles."""
    env = HerdVecEnv(1, SIM, STEER, seed=5)
    sheep = env.sim.state.sheep_pos[0]
    c = flock_centre(sheep)
    r = np.max(np.linalg.norm(sheep - c, axis=1))
    env.step(np.array([2 * PARAMS.angles + 4]))  # ring 2 (R + 12 px), angle 4 (90 deg)
    # the target was computed on the state before the step
    np.testing.assert_allclose(env.executor.targets[0], c + (r + 12.0) * np.array([0.0, 1.0]), atol=1e-9)


def test_env_forces_is_what_step_applies():
    a, b = HerdVecEnv(2, SIM, STEER, seed=4), HerdVecEnv(2, SIM, STEER, seed=4)
    applied = _spy_sim_step(b)
    for actions in ([3, 60], [21, 21], [0, 15]):
        forces = a.forces(np.array(actions))
        a.sim.step(forces)
        b.step(np.array(actions))
        np.testing.assert_array_equal(forces, applied[-1])
        np.testing.assert_array_equal(a.sim.state.shepherd_pos, b.sim.state.shepherd_pos)


# -- 2. the action space ---------------------------------------------------------------------------
def test_action_space_sizes_and_refused_actions():
    assert STEER.n_actions == 64 and EnvConfig().n_actions == 8
    assert EnvConfig(action_space="steering", steering=SteeringActionParams(angles=8, radius_offsets=(3.0, 9.0))
                     ).n_actions == 16
    assert HerdEnv(SIM, STEER).action_space.n == 64 and HerdEnv(SIM, EnvConfig()).action_space.n == 8
    env = HerdVecEnv(2, SIM, STEER, seed=1)
    assert env.n_actions == 64
    before = env.sim.steps.copy()
    for bad in ([64, 0], [0, -1], [0, 1, 2], [[0], [1]], [3]):
        with pytest.raises(ValueError):
            env.step(np.array(bad))
    np.testing.assert_array_equal(env.sim.steps, before)  # a refused decision does not step
    env.step(np.array([63, 0]))  # the extremes are actions
    force = HerdVecEnv(1, SIM, EnvConfig(), seed=1)
    assert force.executor is None and force.n_actions == 8
    with pytest.raises(ValueError):
        force.step(np.array([8]))
    force.step(np.array([7]))
    for bad in ({"action_space": "points"}, {"action_space": None}, {"view_centre": "goal"},
                {"view_centre": "Flock"}, {"steering": {"angles": 16}}):
        with pytest.raises(ValueError):
            EnvConfig(**bad)


def test_the_executor_refuses_actions_outside_its_set():
    ex = SteeringExecutor(1, SteeringActionParams(angles=4, radius_offsets=(5.0,)))
    assert ex.n_actions == 4
    env = HerdVecEnv(1, SIM, STEER, seed=1)
    spec = env.sim.episodes[0]
    ex.reset(0, spec.scene.world, SIM, spec.seed)
    obs = observe(env.sim, 0)
    for bad in ([4], [-1], [1.5]):
        with pytest.raises(ValueError):
            ex.forces([obs], np.array(bad))
    with pytest.raises(ValueError):
        SteeringExecutor(0)


# -- 3. the flock-centred view ---------------------------------------------------------------------
def test_the_flock_centred_view_is_centred_on_the_flock_centre():
    env = HerdVecEnv(1, SIM, STEER, seed=3)
    env.step(np.array([5]))
    env.step(np.array([5]))
    frame = env.observation()[0, -1]  # the current decision's frame
    s = env.sim.state
    world = env.sim.episodes[0].scene.world
    shepherd, sheep = s.shepherd_pos[:1].copy(), s.sheep_pos[:1].copy()
    flock_obs = Observer(STEER.planner, STEER.sheep_mode, centre="flock")
    seen = flock_obs.observe([world], shepherd, sheep)
    np.testing.assert_array_equal(frame, seen.frames[0])
    centre = flock_centre(sheep)
    drawn = render_batch([flock_obs.layer(world)], shepherd, sheep, np.asarray(world.goal, float)[None],
                         seen.subgoal, sheep_mode=STEER.sheep_mode, centre_pos=centre)
    np.testing.assert_array_equal(frame, drawn[0])

    # geometry: the flock circle is drawn about the frame centre, the shepherd where it stands
    c = centre[0]
    ix, iy = np.floor(c)
    c_uv = np.array([c[0] - ix + 41.5, iy + 42.5 - c[1]])  # (col, row) of the centre, sub-pixel
    assert 41.5 <= c_uv[0] < 42.5 and 41.5 <= c_uv[1] < 42.5
    radius = max(np.max(np.linalg.norm(sheep[0] - c, axis=1)), 1.0)
    rows, cols = np.nonzero(frame == SHEEP)
    assert rows.size >= 8
    dist = np.hypot(cols - c_uv[0], rows - c_uv[1])  # a 1 px ring about the centre, rasterized
    np.testing.assert_allclose(dist, radius, atol=1.5)
    assert abs(dist.mean() - radius) < 0.5
    away = s.shepherd_pos[0] - c
    assert np.max(np.abs(away)) > 3.0 and np.max(np.abs(away)) < 40.0, "the shepherd must be in the frame, off centre"
    r = int(iy + 42 - np.floor(s.shepherd_pos[0, 1]))
    col = int(np.floor(s.shepherd_pos[0, 0]) - ix + 42)
    assert np.all(frame[r - 1:r + 2, col - 1:col + 2] == SHEPHERD)
    assert not np.all(frame[41:44, 41:44] == SHEPHERD)

    # the shepherd-centred view of the same state is another frame, with the shepherd in the middle
    own = Observer(STEER.planner, STEER.sheep_mode, centre="shepherd").observe([world], shepherd, sheep).frames[0]
    assert np.all(own[41:44, 41:44] == SHEPHERD)
    assert not np.array_equal(own, frame)
    plain = HerdVecEnv(1, SIM, EnvConfig(action_space="steering"), seed=3)  # default view: shepherd-centred
    assert np.all(plain.observation()[0, -1, 41:44, 41:44] == SHEPHERD)


# -- 4. trackers follow the auto-resets ------------------------------------------------------------
def test_each_new_episode_resets_its_environments_tracker_on_the_new_world(monkeypatch):
    env = HerdVecEnv(2, SHORT, STEER, seed=2)
    calls = []
    original = env.executor.reset

    def spy(i, world, cfg, seed):
        calls.append((i, world, cfg, seed))
        return original(i, world, cfg, seed)

    monkeypatch.setattr(env.executor, "reset", spy)
    shadows = [_tracker(env.sim.episodes[i], SHORT) for i in range(2)]
    applied = _spy_sim_step(env)
    rng = np.random.default_rng(0)
    finished = []
    for k in range(20):
        actions = rng.integers(0, 64, 2)
        obs = [observe(env.sim, i) for i in range(2)]
        expected = np.stack([s.track(o, target_of(a, o.sheep_pos, PARAMS)) for s, o, a in zip(shadows, obs, actions)])
        old_specs = list(env.sim.episodes)
        _, _, term, trunc, infos = env.step(actions)
        np.testing.assert_array_equal(applied[-1], expected)  # also right after an auto-reset
        ended = [i for i in range(2) if infos[i]]
        assert [c[0] for c in calls] == ended
        for (i, world, cfg, seed) in calls:
            spec = env.sim.episodes[i]
            assert spec is not old_specs[i] and infos[i]["episode"]["seed"] == old_specs[i].seed
            assert world is spec.scene.world and seed == spec.seed and cfg is SHORT
            tr = env.executor.trackers[i]
            np.testing.assert_array_equal(tr.goal, np.asarray(spec.scene.world.goal, float))
            assert np.isnan(env.executor.targets[i]).all()  # no point of the new episode yet
            shadows[i] = _tracker(spec, SHORT)
            finished.append(i)
        for i in set(range(2)) - set(ended):
            assert np.isfinite(env.executor.targets[i]).all()
        calls.clear()
    assert len(finished) >= 3 and set(finished) == {0, 1}


# -- 5. model files ---------------------------------------------------------------------------------
def test_a_steering_model_file_keeps_the_action_set_and_the_view(tmp_path):
    path = save_model(tmp_path / "steer.pt", QNetwork(n_actions=64), STEER, {}, "h", 0)
    net, meta = load_model(path)
    assert net.config["n_actions"] == 64
    assert meta["steering"] == PARAMS and isinstance(meta["steering"], SteeringActionParams)
    assert meta["env"]["view_centre"] == "flock" and meta["env"]["action_space"] == "steering"
    # another action set survives the file (tuples, floats, the angle offset)
    odd = SteeringActionParams(angles=8, radius_offsets=(3.0, 9.5), angle_offset_deg=11.25)
    cfg = EnvConfig(action_space="steering", steering=odd)
    _, meta = load_model(save_model(tmp_path / "odd.pt", QNetwork(n_actions=16), cfg, {}, "h", 0))
    assert meta["steering"] == odd and meta["env"]["view_centre"] == "shepherd"
    # a force model has no steering parameters
    _, meta = load_model(save_model(tmp_path / "force.pt", QNetwork(n_actions=8), EnvConfig(), {}, "h", 0))
    assert meta["steering"] is None and meta["env"]["action_space"] == "force"


def test_a_network_that_does_not_fit_the_action_space_is_refused(tmp_path):
    bad = save_model(tmp_path / "eight-outputs.pt", QNetwork(n_actions=8), STEER, {}, "h", 0)
    with pytest.raises(ModelError, match="eight-outputs.pt"):
        load_model(bad)
    bad = save_model(tmp_path / "sixty-four.pt", QNetwork(n_actions=64), EnvConfig(), {}, "h", 0)
    with pytest.raises(ModelError, match="sixty-four.pt"):
        load_model(bad)
    with pytest.raises(ModelError):
        DQNController(str(bad))


def test_an_older_model_file_loads_as_force_actions_and_the_shepherd_view(tmp_path):
    path = save_model(tmp_path / "new.pt", QNetwork(n_actions=8), EnvConfig(), {}, "h", 0)
    blob = torch.load(path, map_location="cpu", weights_only=True)
    for key in ("view_centre", "action_space", "steering"):
        del blob["env"][key]
    old = tmp_path / "old.pt"
    torch.save(blob, old)
    assert "action_space" not in torch.load(old, weights_only=True)["env"]
    net, meta = load_model(old)
    assert meta["env"]["action_space"] == "force" and meta["env"]["view_centre"] == "shepherd"
    assert meta["steering"] is None and net.config["n_actions"] == 8
    ctl = DQNController(str(old))
    assert ctl.executor is None and ctl.observer.centre == "shepherd"


# -- 6. the DQN controller --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def steering_model(tmp_path_factory):
    torch.manual_seed(7)
    net = QNetwork(n_actions=64)
    with torch.no_grad():  # spread the Q-values: the greedy action varies with the view, ties are rare
        net.head[-1].weight.mul_(50.0)
        net.head[-1].bias.mul_(50.0)
    path = tmp_path_factory.mktemp("steer") / "steer.pt"
    return save_model(path, net, STEER, {}, "h", 0)


def test_the_dqn_controller_executes_its_greedy_point_with_the_tracker(steering_model):
    ctl = DQNController(str(steering_model))
    assert ctl.executor is not None and ctl.observer.centre == "flock"
    spec = make_episode("filter-1", 11, SIM)
    sim = HerdSim([spec], SIM)
    ctl.reset(spec.scene.world, SIM, spec.seed)
    assert ctl.last_action is None and np.isnan(ctl.executor.targets).all()
    shadow = _tracker(spec, SIM)
    view = Observer(STEER.planner, STEER.sheep_mode, centre="flock")
    for _ in range(8):
        obs = observe(sim, 0)
        force = ctl.act(obs)
        a = ctl.last_action
        assert isinstance(a, int) and 0 <= a < 64 and a == int(np.argmax(ctl.last_q))
        target = target_of(a, obs.sheep_pos, ctl.meta["steering"])
        np.testing.assert_array_equal(force, shadow.track(obs, target))
        np.testing.assert_array_equal(ctl.executor.targets[0], target)
        seen = view.observe([spec.scene.world], obs.shepherd_pos[None], obs.sheep_pos[None])
        np.testing.assert_array_equal(ctl.last_frame, seen.frames[0])
        sim.step(force[None])
    # a new episode resets the tracker and the chosen action
    other = make_episode("filter-0", 12, SIM)
    ctl.reset(other.scene.world, SIM, other.seed)
    assert ctl.last_action is None and np.isnan(ctl.executor.targets).all()
    np.testing.assert_array_equal(ctl.executor.trackers[0].goal, np.asarray(other.scene.world.goal, float))


def test_act_batch_gives_the_forces_of_act_one_by_one(steering_model):
    specs = [make_episode(kind, seed, SHORT) for kind, seed in (("filter-0", 21), ("filter-1", 22), ("filter-0", 23))]
    batched = [DQNController(str(steering_model)) for _ in specs]
    alone = [DQNController(str(steering_model)) for _ in specs]
    sims = HerdSim(specs, SHORT), HerdSim(specs, SHORT)
    for cs in (batched, alone):
        for c, spec in zip(cs, specs):
            c.reset(spec.scene.world, SHORT, spec.seed)
    # one shared network: run_batch would let them act together
    assert batched[0].net is batched[2].net and batched[0].batch_group == batched[1].batch_group is not None
    decisions = 0
    while not sims[0].done.all():
        running = np.flatnonzero(~sims[0].done)
        np.testing.assert_array_equal(running, np.flatnonzero(~sims[1].done))
        f_batch = np.zeros((len(specs), 2))
        f_alone = np.zeros((len(specs), 2))
        f_batch[running] = DQNController.act_batch([batched[i] for i in running],
                                                   [observe(sims[0], int(i)) for i in running])
        for i in running:
            f_alone[i] = alone[i].act(observe(sims[1], int(i)))
        np.testing.assert_array_equal(f_batch, f_alone)
        assert [batched[i].last_action for i in running] == [alone[i].last_action for i in running]
        np.testing.assert_array_equal(np.stack([batched[i].executor.targets[0] for i in running]),
                                      np.stack([alone[i].executor.targets[0] for i in running]))
        for sim, f in zip(sims, (f_batch, f_alone)):
            sim.step(f)
        decisions += running.size
    assert decisions >= 6
    ra, rb = sims[0].results(), sims[1].results()
    assert [(r.status, r.steps, r.shepherd_path_m) for r in ra] == [(r.status, r.steps, r.shepherd_path_m) for r in rb]


# -- 7. demonstrations in a steering environment ----------------------------------------------------
@pytest.mark.parametrize("actions", [PARAMS, SteeringActionParams(angles=8, radius_offsets=(4.0, 10.0))])
def test_the_labeller_snaps_the_teachers_target_to_the_envs_points(actions):
    cfg = EnvConfig(action_space="steering", view_centre="flock", steering=actions)
    env = HerdVecEnv(2, SIM, cfg, seed=6)
    labeller = ExpertLabeller(env, "complex-steering", {"stop_turn": False})
    assert all(isinstance(e, SnappedTargetRule) and e.actions == actions for e in labeller.experts)
    assert all(e.rule.params.stop_turn is False for e in labeller.experts)
    twins = [SnappedTargetRule("complex-steering", actions=actions, stop_turn=False) for _ in range(2)]
    for t, spec in zip(twins, env.sim.episodes):
        t.reset(spec.scene.world, SIM, spec.seed)
    seen = []
    for _ in range(6):
        labels = labeller.labels()
        expected = [t.rule_action(observe(env.sim, i)) for i, t in enumerate(twins)]
        assert labels.dtype == np.int64 and labels.tolist() == expected
        assert ((labels >= 0) & (labels < actions.n_actions)).all()
        seen += labels.tolist()
        _, _, term, trunc, _ = env.step(labels)
        assert not (term.any() or trunc.any())
    if actions == PARAMS:
        assert len(set(seen)) > 1  # the teacher's point moves with the flock


def test_demo_config_takes_the_experts_parameters():
    cfg = DemoConfig(expert="complex-steering", expert_params={"stop_turn": False})
    assert cfg.enabled and cfg.expert_params == {"stop_turn": False}
    for bad in ({"no_such": 1}, {"stop_turn": "maybe"}):
        with pytest.raises(ValueError):
            DemoConfig(expert="complex-steering", expert_params=bad)
    with pytest.raises(ValueError):
        DemoConfig(expert="complex-steering", expert_params=[("stop_turn", False)])


# -- 8. exporting realizability clones --------------------------------------------------------------
@pytest.fixture(scope="module")
def measured(tmp_path_factory):
    """A tiny flock-view measurement with a closed loop of 2 episodes per scenario."""
    from herd_policy.realizability import RealizabilityConfig, measure

    rc = RealizabilityConfig(view="flock-view", train_decisions=64, heldout_decisions=16, epochs=1, batch=16,
                             eval_episodes=2, max_steps=60, envs=2)
    out = tmp_path_factory.mktemp("realize")
    summary = measure(rc, out, log=lambda m: None)
    return rc, out, summary


def _clone_net(path):
    blob = torch.load(path, map_location="cpu", weights_only=False)
    net = QNetwork.from_config(blob["network"])
    net.load_state_dict(blob["state_dict"])
    return net.eval()


def test_the_measurement_writes_a_model_of_its_clone(measured):
    rc, out, summary = measured
    assert (out / "model.pt").stat().st_size > 0
    net, meta = load_model(out / "model.pt")
    assert meta["env"]["action_space"] == "steering" and meta["env"]["view_centre"] == "flock"
    assert meta["steering"] == rc.actions() and tuple(meta["env"]["scenarios"]) == rc.scenarios
    clone = _clone_net(out / "clone.pt")
    assert net.config == clone.config
    for k, v in clone.state_dict().items():
        assert torch.equal(net.state_dict()[k], v), k
    assert meta["train"]["realizability"]["view"] == "flock-view"


class _Recording(DQNController):
    """A DQN controller that keeps the actions it took this episode."""

    def reset(self, world, cfg, seed):
        super().reset(world, cfg, seed)
        self.taken = []

    def _decide(self, q, obs):
        force = super()._decide(q, obs)
        self.taken.append(self.last_action)
        return force


def _episodes(rc):
    """The closed-loop episodes of a measurement: seeds ``eval_seed + i`` of each scenario."""
    cfg = rc.sim_config()
    return cfg, [make_episode(sc, rc.eval_seed + i, cfg) for sc in rc.scenarios for i in range(rc.eval_episodes)]


def _drive(model_path, specs, cfg):
    """Run the model with the DQN controller (batched, run_episodes); the results and the controllers."""
    made = []

    def controller():
        made.append(_Recording(str(model_path)))
        return made[-1]

    results, _ = run_episodes(specs, controller, cfg)
    return results, made


def _rows(results):
    return sorted(({"scenario": r.scenario, "seed": r.seed, "status": r.status, "steps": r.steps} for r in results),
                  key=lambda r: (r["scenario"], r["seed"]))


def test_the_exported_model_drives_the_measured_closed_loop(measured):
    rc, out, summary = measured
    cfg, specs = _episodes(rc)
    results, made = _drive(out / "model.pt", specs, cfg)
    assert _rows(results) == summary["closed_loop"]["episodes"]
    assert len(summary["closed_loop"]["episodes"]) == 2 * rc.eval_episodes
    assert all(len(c.taken) == -(-r.steps // cfg.episode.frame_skip) for c, r in zip(made, results))


@pytest.mark.parametrize("teacher_params", [
    (),
    (("stop_turn", False),),  # a planning parameter: the tracker is the same
])
def test_an_exported_clone_chooses_the_clones_points_decision_by_decision(measured, tmp_path, teacher_params):
    """A clone whose choice varies with the view (the tiny trained one picks one point
    throughout): the measurement's closed loop (``realizability.run`` with the clone acting) and
    the DQN controller on the exported model take the same actions at every decision."""
    from dataclasses import replace

    from herd_policy.realizability import export_model, run, save_clone

    rc = replace(measured[0], teacher_params=teacher_params)
    torch.manual_seed(3)
    net = QNetwork(n_actions=64)
    with torch.no_grad():
        net.head[-1].weight.mul_(50.0)
        net.head[-1].bias.mul_(50.0)
    net.eval()
    save_clone(net, rc, tmp_path / "clone.pt")
    export_model(tmp_path / "clone.pt", tmp_path / "model.pt")
    cfg, specs = _episodes(rc)
    loop = run(specs, cfg, rc, len(specs), net=net, record=True, log=lambda m: None)
    assert len(set(loop.action.tolist())) > 2
    results, made = _drive(tmp_path / "model.pt", specs, cfg)
    assert _rows(results) == _rows_of(loop.results)
    for k, ctl in enumerate(made):
        assert ctl.taken == loop.action[loop.episode == k].tolist(), f"episode {k}"
    assert sum(len(c.taken) for c in made) == loop.decisions


def test_a_teacher_whose_parameters_change_the_tracker_has_no_model_form(measured, tmp_path):
    """A teacher with a tracker parameter (arrive_gain) executes its points otherwise than the
    product's default tracker would: its clone is refused export, naming the parameter, and a
    steering regime refuses such an expert the same way."""
    from dataclasses import replace

    from herd_policy.realizability import export_model, save_clone

    rc = replace(measured[0], teacher_params=(("arrive_gain", 0.5), ("stop_turn", False)))
    save_clone(QNetwork(n_actions=64), rc, tmp_path / "clone.pt")
    with pytest.raises(ValueError, match="arrive_gain"):
        export_model(tmp_path / "clone.pt", tmp_path / "model.pt")
    assert not (tmp_path / "model.pt").exists()
    env = HerdVecEnv(1, SimConfig().replace(episode={"max_steps": 40}), EnvConfig(action_space="steering"), seed=0)
    with pytest.raises(ValueError, match="arrive_gain"):
        ExpertLabeller(env, "complex-steering", {"arrive_gain": 0.5})


def _rows_of(dicts):
    return sorted(({k: r[k] for k in ("scenario", "seed", "status", "steps")} for r in dicts),
                  key=lambda r: (r["scenario"], r["seed"]))


def test_export_refuses_clones_without_a_model_form_and_foreign_files(measured, tmp_path, capsys):
    from herd_policy.realizability import export_model, main

    rc, out, _ = measured
    blob = torch.load(out / "clone.pt", map_location="cpu", weights_only=False)
    plan = dict(blob, realizability={**blob["realizability"], "view": "view+plan"}, view="view+plan")
    torch.save(plan, tmp_path / "plan.pt")
    with pytest.raises(ValueError, match="view\\+plan"):
        export_model(tmp_path / "plan.pt", tmp_path / "plan-model.pt")
    group = dict(blob, realizability={**blob["realizability"], "anchor": "group"})
    torch.save(group, tmp_path / "group.pt")
    with pytest.raises(ValueError, match="group"):
        export_model(tmp_path / "group.pt", tmp_path / "group-model.pt")
    (tmp_path / "garbage.pt").write_bytes(b"not a torch file at all")
    with pytest.raises(ValueError, match="garbage.pt is not a readable clone file"):
        export_model(tmp_path / "garbage.pt", tmp_path / "garbage-model.pt")
    with pytest.raises(ValueError, match="not a readable clone file"):
        export_model(tmp_path / "missing.pt", tmp_path / "missing-model.pt")
    assert not list(tmp_path.glob("*-model.pt"))
    # the command line: an error message and status 2, or the model file
    assert main(["--export", str(tmp_path / "garbage.pt"), str(tmp_path / "cli-bad.pt")]) == 2
    assert "not a readable clone file" in capsys.readouterr().err and not (tmp_path / "cli-bad.pt").exists()
    assert main(["--export", str(out / "clone.pt"), str(tmp_path / "cli.pt")]) == 0
    net, meta = load_model(tmp_path / "cli.pt")
    assert meta["steering"] == rc.actions() and meta["env"]["view_centre"] == "flock"
    ref, _ = load_model(out / "model.pt")
    assert all(torch.equal(ref.state_dict()[k], v) for k, v in net.state_dict().items())
