"""Double-DQN target and loss on a hand-made batch, the epsilon schedule, the Learner."""

import numpy as np
import pytest
import torch
from torch import nn

from herd_policy.dqn import EpsilonSchedule, Learner, LearnerConfig, double_dqn_loss, double_dqn_target, epsilon_greedy
from herd_policy.replay import ReplayBatch


def linear(weights):
    net = nn.Linear(2, 3, bias=False)
    with torch.no_grad():
        net.weight.copy_(torch.tensor(weights, dtype=torch.float32))
    return net


# Q_online(s) = (s0, s1, s0 + s1); Q_target(s) = (2 s0, 3 s1, (s0 + s1) / 2)
ONLINE = [[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]]
TARGET = [[2.0, 0.0], [0.0, 3.0], [0.5, 0.5]]
BATCH = dict(
    obs=torch.tensor([[1.0, 0.0], [0.0, 1.0], [0.5, 0.5]]),
    action=torch.tensor([0, 1, 2]),
    reward=torch.tensor([1.0, -1.0, 0.5]),
    next_obs=torch.tensor([[1.0, 2.0], [1.0, 2.0], [3.0, 1.0]]),
    terminated=torch.tensor([0.0, 1.0, 0.0]),
    weights=torch.tensor([1.0, 0.5, 0.25]),
)


def test_double_dqn_target_by_hand():
    online, target = linear(ONLINE), linear(TARGET)
    y = double_dqn_target(online, target, BATCH["reward"], BATCH["next_obs"], BATCH["terminated"], 0.99)
    # s' = (1, 2): online Q (1, 2, 3) picks a = 2, target values it 1.5 (vanilla DQN would take 6)
    # terminated: y = r;  s' = (3, 1): online (3, 1, 4) picks 2, target 2.0
    assert y.tolist() == pytest.approx([1.0 + 0.99 * 1.5, -1.0, 0.5 + 0.99 * 2.0])


def test_double_dqn_loss_and_td_by_hand():
    online, target = linear(ONLINE), linear(TARGET)
    loss, td = double_dqn_loss(online, target, gamma=0.99, huber_delta=1.0, **BATCH)
    # Q(s, a) = 1, 1, 1 -> td = 1.485, -2, 1.48; Huber (delta 1) = |td| - 0.5
    assert td.tolist() == pytest.approx([1.485, -2.0, 1.48])
    assert float(loss.detach()) == pytest.approx((0.985 * 1.0 + 1.5 * 0.5 + 0.98 * 0.25) / 3.0)
    loss.backward()
    assert online.weight.grad is not None and target.weight.grad is None
    small = double_dqn_loss(online, target, **{**BATCH, "weights": None}, huber_delta=10.0)[0]
    assert float(small.detach()) == pytest.approx((1.485 ** 2 + 4.0 + 1.48 ** 2) / 2.0 / 3.0)  # quadratic zone


def test_epsilon_schedule_breakpoints():
    eps = EpsilonSchedule()
    assert eps(0) == 1.0 and eps(25_000) == pytest.approx(0.75) and eps(50_000) == pytest.approx(0.5)
    assert eps(125_000) == pytest.approx(0.26) and eps(200_000) == pytest.approx(0.02) and eps(10**7) == 0.02
    custom = EpsilonSchedule(mid_step=10, end_step=30)
    assert [custom(s) for s in (0, 5, 10, 20, 30)] == pytest.approx([1.0, 0.75, 0.5, 0.26, 0.02])
    # the second slope is the smaller one by default
    assert (1.0 - 0.5) / eps.mid_step > (0.5 - 0.02) / (eps.end_step - eps.mid_step)
    with pytest.raises(ValueError):
        EpsilonSchedule(mid_step=10, end_step=5)


def test_epsilon_greedy():
    q = np.array([[0.0, 2.0, 1.0], [5.0, 0.0, 0.0]])
    assert epsilon_greedy(q, 0.0, np.random.default_rng(0)).tolist() == [1, 0]
    a = epsilon_greedy(np.zeros((3000, 4)) + [0, 0, 0, 1], 1.0, np.random.default_rng(1))
    assert np.all(np.bincount(a, minlength=4) > 600)
    assert np.array_equal(epsilon_greedy(q, 0.5, np.random.default_rng(2)), epsilon_greedy(q, 0.5, np.random.default_rng(2)))


def random_batch(rng, n=8):
    obs = rng.integers(0, 256, (n, 4, 84, 84), dtype=np.uint8)
    nxt = rng.integers(0, 256, (n, 4, 84, 84), dtype=np.uint8)
    return ReplayBatch(obs, rng.integers(0, 8, n), rng.normal(size=n).astype(np.float32), nxt,
                       (rng.random(n) < 0.2).astype(np.float32), np.ones(n, np.float32), np.arange(n), 0.4)


def test_learner_update_sync_and_determinism():
    torch.set_num_threads(2)
    cfg = LearnerConfig(target_sync=3, seed=7)
    a, b = Learner(config=cfg), Learner(config=cfg)
    assert a.fused  # fused Adam works on CPU in torch 2.13
    assert all(torch.equal(p, q) for p, q in zip(a.online.parameters(), b.online.parameters()))
    batch = random_batch(np.random.default_rng(0))
    outs = []
    for k in range(3):
        out = a.update(batch)
        outs.append(out)
        b.update(batch)
        if k < 2:
            assert not out["synced"]
            assert not torch.equal(a.online.head[2].weight, a.target.head[2].weight)
    assert outs[-1]["synced"] and torch.equal(a.online.head[2].weight, a.target.head[2].weight)
    assert outs[0]["td"].shape == (8,) and np.isfinite(outs[0]["loss"])
    assert outs[-1]["loss"] < outs[0]["loss"]  # the same batch three times
    assert all(torch.equal(p, q) for p, q in zip(a.online.parameters(), b.online.parameters()))


def test_learner_state_dict_round_trip_and_channels_last():
    torch.set_num_threads(2)
    rng = np.random.default_rng(1)
    a = Learner({"n_actions": 8, "hidden": 64}, LearnerConfig(seed=3))
    a.update(random_batch(rng))
    state = a.state_dict()
    b = Learner.from_state_dict(state)
    obs = rng.integers(0, 256, (2, 4, 84, 84), dtype=np.uint8)
    assert b.updates == 1 and np.array_equal(a.q_values(obs), b.q_values(obs))
    c = Learner.from_state_dict(state, channels_last=True)
    assert np.allclose(c.q_values(obs), a.q_values(obs), atol=1e-4)
    with pytest.raises(ValueError, match="network"):
        Learner({"hidden": 32}).load_state_dict(state)
    act = b.act(obs, 0.0, np.random.default_rng(0))
    assert act.tolist() == np.argmax(b.q_values(obs), axis=1).tolist()


def test_softmax_loss_by_hand():
    from herd_policy.dqn import softmax_loss

    q = torch.tensor([[2.0, 0.0], [0.0, 0.0]])
    a = torch.tensor([0, 1])
    expected0 = -np.log(np.exp(1.0) / (np.exp(1.0) + 1.0))  # temperature 2: logits (1, 0)
    assert float(softmax_loss(q, a, torch.tensor([1.0, 0.0]), 2.0)) == pytest.approx(expected0, rel=1e-6)
    assert float(softmax_loss(q, a, torch.tensor([0.0, 1.0]), 2.0)) == pytest.approx(np.log(2.0), rel=1e-6)
    assert float(softmax_loss(q, a, torch.zeros(2), 2.0)) == 0.0


def test_supervised_term_teaches_the_experts_action():
    """Repeated updates on one demonstration batch make the expert's actions the greedy ones
    (with the default supervised loss, the softmax cross-entropy)."""
    from herd_policy.demos import MixedBatch

    rng = np.random.default_rng(0)
    obs = rng.integers(0, 255, size=(16, 4, 84, 84), dtype=np.uint8)
    expert = rng.integers(0, 8, size=16)
    batch = MixedBatch(obs, expert, np.zeros(16, np.float32), obs, np.ones(16, np.float32),
                       np.ones(16, np.float32), expert.astype(np.int64), 0)
    learner = Learner(None, LearnerConfig(margin_weight=10.0, lr=1e-3, seed=1))
    first = learner.update(batch)["supervised"]
    for _ in range(60):
        last = learner.update(batch)["supervised"]
    assert last < 0.5 * first
    assert np.mean(np.argmax(learner.q_values(obs), axis=1) == expert) >= 0.9
    # Without labels the same batch has no supervised term.
    assert learner.update(batch._replace(label=np.full(16, -1)))["supervised"] == 0.0


def test_labels_teach_even_when_the_taken_action_differs():
    """Expert-labelled agent rows (``label_agent``): the learner took action 0, the expert says
    5; the label is what is taught."""
    from herd_policy.demos import MixedBatch

    rng = np.random.default_rng(2)
    obs = rng.integers(0, 255, size=(8, 4, 84, 84), dtype=np.uint8)
    batch = MixedBatch(obs, np.zeros(8, np.int64), np.zeros(8, np.float32), obs, np.ones(8, np.float32),
                       np.ones(8, np.float32), np.full(8, 5, np.int64), 8)
    learner = Learner(None, LearnerConfig(margin_weight=10.0, lr=1e-3, seed=3))
    for _ in range(40):
        learner.update(batch)
    assert np.all(np.argmax(learner.q_values(obs), axis=1) == 5)


def test_the_supervised_loss_is_the_softmax_and_others_are_refused():
    assert LearnerConfig().supervised == "softmax"
    for bad in ("hinge", "margin"):  # DQfD's margin loss left main after commit d7f5dfe
        with pytest.raises(ValueError, match="supervised"):
            LearnerConfig(supervised=bad)
    with pytest.raises(ValueError, match="temperature"):
        LearnerConfig(temperature=0.0)
