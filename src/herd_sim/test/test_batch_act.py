"""run_batch's batch protocol: controllers with ``act_batch`` and an equal ``batch_group`` act
together, the others one by one, and the results are those of every controller acting alone."""

import numpy as np

from herd_sim.control import batch_groups, run_batch
from herd_sim.episode import make_episode
from herd_sim.params import SimConfig


class Chase:
    """Head for a point behind the flock; ``act_batch`` for the whole group at once."""

    name = "chase"
    subgoal = None
    calls: list = []

    def __init__(self, gain=3.0, group="a"):
        self.gain, self.batch_group = gain, group

    def reset(self, world, cfg, seed):
        self.decisions = 0

    def act(self, obs):
        self.decisions += 1
        c = obs.sheep_pos.mean(0)
        away = (c - obs.goal) / max(np.linalg.norm(c - obs.goal), 1e-9)
        return self.gain * (c + 12.0 * away - obs.shepherd_pos) - obs.shepherd_vel

    @classmethod
    def act_batch(cls, controllers, observations):
        cls.calls.append(len(controllers))
        return np.stack([c.act(o) for c, o in zip(controllers, observations)])


class Alone(Chase):
    """The same, with no batch group: acts one by one."""

    def __init__(self, gain=3.0):
        super().__init__(gain, None)


def test_groups_are_by_class_and_batch_group():
    cs = [Chase(group="a"), Alone(), Chase(group="b"), Chase(group="a"), Chase(group="b"), Chase(group="c")]
    together, alone = batch_groups(cs, range(len(cs)))
    assert together == [[0, 3], [2, 4]] and alone == [1, 5]


def test_grouped_and_single_controllers_in_one_batch_give_the_results_of_each_alone():
    cfg = SimConfig().replace(episode={"max_steps": 400})
    episodes = [make_episode("open", s, cfg) for s in range(3)]
    made = lambda: [Chase(3.0, "a"), Chase(3.0, "a"), Alone(2.0), Chase(2.5, "b"), Chase(2.5, "b"), Alone(3.0)]
    specs = [episodes[0], episodes[1], episodes[2], episodes[0], episodes[2], episodes[1]]
    Chase.calls.clear()
    batched, _ = run_batch(specs, made(), cfg)
    assert Chase.calls and max(Chase.calls) == 2  # the groups acted together
    Chase.calls.clear()
    plain, _ = run_batch(specs, made(), cfg, batch_act=False)
    assert not Chase.calls
    alone = [run_batch([e], [c], cfg)[0][0] for e, c in zip(specs, made())]
    for a, b, c in zip(batched, plain, alone):
        assert (a.status, a.steps, a.shepherd_path_m, a.flock_path_m) == (b.status, b.steps, b.shepherd_path_m,
                                                                          b.flock_path_m)
        assert (a.status, a.steps, a.shepherd_path_m, a.flock_path_m) == (c.status, c.steps, c.shepherd_path_m,
                                                                          c.flock_path_m)
