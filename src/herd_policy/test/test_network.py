"""The Q-network (Nature trunk, and the small one of issue 22's arm 3): shapes, parameter counts,
config round-trip."""

import pytest
import torch

from herd_policy.network import QNetwork


def test_output_shape_and_dtype():
    torch.manual_seed(0)
    net = QNetwork()
    obs = torch.randint(0, 256, (3, 4, 84, 84), dtype=torch.uint8)
    q = net(obs)
    assert q.shape == (3, 8) and q.dtype == torch.float32
    assert torch.allclose(net(obs.float() / 255.0), q)  # the /255 scaling happens inside


def test_nature_trunk_parameter_count():
    net = QNetwork()
    # conv 4->32 8x8, 32->64 4x4, 64->64 3x3, FC 3136->512, 512->8 (weights + biases)
    expected = (4 * 32 * 64 + 32) + (32 * 64 * 16 + 64) + (64 * 64 * 9 + 64) + (3136 * 512 + 512) + (512 * 8 + 8)
    assert sum(p.numel() for p in net.parameters()) == expected == 1_688_232
    convs = [m for m in net.features if isinstance(m, torch.nn.Conv2d)]
    assert [(c.out_channels, c.kernel_size, c.stride) for c in convs] == [(32, (8, 8), (4, 4)), (64, (4, 4), (2, 2)), (64, (3, 3), (1, 1))]


def test_from_config_round_trip():
    net = QNetwork(n_actions=5, hidden=64)
    clone = QNetwork.from_config(net.config)
    clone.load_state_dict(net.state_dict())
    obs = torch.randint(0, 256, (2, 4, 84, 84), dtype=torch.uint8)
    assert clone.config == {"n_actions": 5, "in_channels": 4, "frame_size": 84, "hidden": 64}
    assert torch.equal(clone(obs), net(obs))


def test_bad_config_raises():
    with pytest.raises(ValueError, match="unknown"):
        QNetwork.from_config({"n_actions": 8, "dropout": 0.1})
    with pytest.raises(ValueError, match="n_actions"):
        QNetwork(n_actions=0)
    with pytest.raises(ValueError, match="trunk"):
        QNetwork(trunk="resnet")


def test_the_small_trunk_sees_the_frame_averaged_to_42_px():
    """avg-pool 2x2, conv 4->16 4x4/2, 16->32 3x3/2, 32->32 3x3/1 (42 -> 20 -> 9 -> 7), FC 1568 -> hidden."""
    net = QNetwork(n_actions=64, hidden=256, trunk="small")
    expected = (4 * 16 * 16 + 16) + (16 * 32 * 9 + 32) + (32 * 32 * 9 + 32) + (1568 * 256 + 256) + (256 * 64 + 64)
    assert sum(p.numel() for p in net.parameters()) == expected
    assert isinstance(net.features[0], torch.nn.AvgPool2d) and net.trunk == "small"
    obs = torch.randint(0, 256, (3, 4, 84, 84), dtype=torch.uint8)
    assert net(obs).shape == (3, 64)
    # Only the 2 x 2 means matter: a frame changed within each 2 x 2 block, means kept, gives the same Q.
    flat = obs.float()
    jitter = torch.zeros_like(flat)
    jitter[..., 0::2, 0::2], jitter[..., 1::2, 1::2] = 1.0, -1.0
    with torch.no_grad():
        assert torch.allclose(net(flat / 255.0), net((flat + jitter) / 255.0), atol=1e-5)


def test_a_small_trunk_round_trips_and_a_nature_config_names_no_trunk():
    net = QNetwork(n_actions=5, hidden=32, trunk="small")
    clone = QNetwork.from_config(net.config)
    clone.load_state_dict(net.state_dict())
    obs = torch.randint(0, 256, (2, 4, 84, 84), dtype=torch.uint8)
    assert clone.config["trunk"] == "small" and torch.equal(clone(obs), net(obs))
    assert "trunk" not in QNetwork().config  # model files written before the option read as before


# -- the ensemble's batched forward ------------------------------------------------------------
# QEnsemble runs its members as one network when autograd is off (acting); it must give the
# Q-values of the members one after another bit for bit, on the frames the shipped model sees.

def _shipped_frames(decisions_per_episode: int = 150):
    """Frame stacks ``(N, 4, 84, 84)`` uint8 the shipped ensemble sees acting in-process: make
    demo's episode (filter-1 seed 0) and two others, with the network and model file as shipped."""
    import numpy as np

    from herd_policy.actions import action_to_force
    from herd_policy.controller import DQNController
    from herd_sim.control import Observation
    from herd_sim.params import SimConfig
    from herd_sim.sequence import EpisodeSequence

    ctrl = DQNController()  # the shipped default model
    cfg = SimConfig()
    stacks = []
    for kind, seed in (("filter-1", 0), ("filter-0", 3), ("random", 1)):
        seq = EpisodeSequence(kind, seed, 1, cfg)
        seq.start_next()
        ctrl.reset(seq.world, cfg, seed)
        for k in range(decisions_per_episode):
            s = seq.sim.state
            obs = Observation(s.sheep_pos[0].copy(), s.sheep_vel[0].copy(), s.shepherd_pos[0].copy(),
                              s.shepherd_vel[0].copy(), seq.world.goal, seq.world.goal_radius, 5 * k)
            stacks.append(ctrl.observe(obs))
            with torch.inference_mode():
                q = ctrl.net(torch.from_numpy(stacks[-1])).numpy()[0]
            force = action_to_force(np.array([int(np.argmax(q))]), ctrl.rng, ctrl.actions)[0]  # as act()
            if seq.apply(force):
                break
    return ctrl.net, torch.from_numpy(np.concatenate(stacks))


@pytest.fixture(scope="module")
def shipped():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the policy node's setting
    try:
        yield _shipped_frames()
    finally:
        torch.set_num_threads(threads)


def test_the_batched_ensemble_equals_its_members_bit_for_bit_on_the_shipped_models_frames(shipped):
    net, frames = shipped
    assert len(net.members) == 5 and frames.shape[0] >= 300
    try:
        with torch.inference_mode():
            for batch in (1, 8, 64):  # acting is batch 1; evaluation and training batch more
                for i in range(0, frames.shape[0], batch):
                    x = frames[i:i + batch]
                    reference = net.forward_members(x)
                    for workers in (1, 2, 3):  # the policy node's default is 2
                        net.workers = workers
                        assert torch.equal(net(x), reference), f"frames {i}..{i + batch}, {workers} workers"
        with torch.no_grad():  # a pool thread takes the caller's mode
            net.workers = 2
            assert torch.equal(net(frames[:4]), net.forward_members(frames[:4]))
    finally:
        net.workers = 1


def test_the_batched_ensemble_follows_changed_weights_and_leaves_autograd_to_the_members(shipped):
    from herd_policy.network import QEnsemble

    torch.manual_seed(1)
    ens = QEnsemble([QNetwork(), QNetwork()])
    obs = shipped[1][:4]
    with torch.no_grad():
        before = ens(obs)
        ens.members[1].head[2].bias.add_(1.0)  # in place: the batched weights are rebuilt
        after = ens(obs)
        assert torch.equal(after, ens.forward_members(obs)) and torch.allclose(after, before + 0.5)
        ens.members[0].load_state_dict(ens.members[1].state_dict())
        assert torch.equal(ens(obs), ens.forward_members(obs))
    q = ens(obs)  # autograd on: the members' own forward, gradients reach them
    q.sum().backward()
    assert all(p.grad is not None for p in ens.parameters())
