"""The snapped rule: a rule controller's force mapped onto the DQN's 8 noisy actions."""

import numpy as np
import pytest

from herd_policy.actions import DIRECTIONS, ActionParams
from herd_policy.expert import SnappedRule, nearest_action
from herd_sim.control import observe, run_episodes
from herd_sim.episode import HerdSim, make_episode
from herd_sim.params import SimConfig


def test_nearest_action_picks_the_closest_direction():
    assert nearest_action(DIRECTIONS * 3.0).tolist() == list(range(8))
    turned = np.array([[np.cos(a), np.sin(a)] for a in np.deg2rad([20.0, 70.0, 200.0, -30.0])])
    assert nearest_action(turned).tolist() == [0, 2, 4, 7]


@pytest.mark.parametrize("rule", ["simple", "complex"])
def test_snapped_force_has_the_action_magnitude_and_stays_in_the_rule_sector(rule):
    cfg = SimConfig()
    spec = make_episode("filter-0", 5, cfg)
    sim = HerdSim([spec], cfg)
    snapped = SnappedRule(rule)
    snapped.reset(spec.scene.world, cfg, spec.seed)
    for _ in range(5):
        obs = observe(sim, 0)
        force = snapped.act(obs)
        rule_force = snapped.rule.act(obs)  # the rule is deterministic given its memory; compare sectors
        assert np.hypot(*force) == pytest.approx(ActionParams().force)
        assert snapped.last_action == int(nearest_action(rule_force)[0])
        angle = np.degrees(np.arctan2(force[1], force[0]) - snapped.last_action * np.pi / 4)
        assert abs((angle + 180) % 360 - 180) <= ActionParams().noise_clip_deg + 1e-9
        sim.step(force[None])


def test_snapped_complex_rule_still_herds():
    """The demonstrations are worth imitating: the snapped complex rule delivers the flock."""
    cfg = SimConfig().replace(episode={"max_steps": 5000})
    results, _ = run_episodes([make_episode("filter-1", s, cfg) for s in range(4)], lambda: SnappedRule("complex"), cfg)
    assert sum(r.success for r in results) >= 3
