import numpy as np
from rvmtd_ros.evaluate import evaluate_greedy, evaluation_starts
from rvmtd_ros.nav_env import NavigationEnv
from sim_bridge.planning import compass_steps_to_goal


class Heading:
    """A stand-in policy that always prefers one compass action."""

    n_actions = 8

    def __init__(self, action):
        self.action = action

    def q_values(self, s, explore=False):
        q = np.zeros(8)
        q[self.action] = 1.0
        return q


def test_starts_are_reachable_and_carry_their_optimum():
    env = NavigationEnv('s1')
    starts, optimal = evaluation_starts(env, 5, seed=1)
    assert starts.shape == (5, 2) and optimal.shape == (5,)
    for p, o in zip(starts, optimal):
        assert o == compass_steps_to_goal(env.occ_map, p, env.task.goal, env.task.goal_radius,
                                          radius=env.world.robot.radius)
        assert o >= 1


def test_a_policy_straight_at_the_goal_is_optimal_and_a_wrong_one_is_not():
    env = NavigationEnv('s1')
    gx, gy = env.task.goal
    # two starts due west of the landmark, in open floor: east is the optimal policy
    pts = np.array([[gx - 2.6, gy], [gx - 3.1, gy]])
    opt = np.array([4, 5])  # ceil((d - 1 m radius) / 0.5 m)
    east = evaluate_greedy(Heading(0), env=env, starts=(pts, opt))
    assert east.reached.all() and list(east.steps) == [4, 5]
    assert east.within_10pct == 1.0 and east.median_ratio == 1.0
    # without the action mask: west presses into the interior wall until the step limit
    west = evaluate_greedy(Heading(4), env=NavigationEnv('s1', action_mask=False),
                           starts=(pts, opt))
    assert not west.reached.any() and west.within_10pct == 0.0
    assert list(west.steps) == [env.task.max_steps] * 2
