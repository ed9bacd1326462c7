import numpy as np
import pytest
from rvmtd_ros.evaluate import GreedyEvaluation, evaluate_greedy, evaluation_starts
from rvmtd_ros.nav_env import NavigationEnv
from rvmtd_ros.optimum import optimum_for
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
    opt = optimum_for(env)
    ev = evaluation_starts(env, 5, seed=1, optimum=opt)
    starts, optimal = ev
    assert starts.shape == (5, 2) and optimal.shape == (5,)
    for p, o, lat in zip(starts, optimal, ev.lattice):
        assert o == opt.steps((p[0], p[1], 0.0)) and o >= 1
        assert lat == compass_steps_to_goal(env.occ_map, p, env.task.goal,
                                            env.task.goal_radius,
                                            radius=env.world.robot.radius)


def test_figures_are_fractions_over_the_starts():
    ev = GreedyEvaluation(np.array([4, 10, 5]), np.array([4, 12, 100]),
                          np.array([True, True, False]), lattice=np.array([4, 8, 5]))
    f = ev.figures()
    assert f['greedy_reach'] == pytest.approx(2 / 3)
    assert f['greedy_steps_over_optimal'] == pytest.approx((1.0 + 1.2) / 2)
    assert f['greedy_within_10pct'] == pytest.approx(1 / 3)
    assert f['greedy_steps_over_lattice'] == pytest.approx((1.0 + 1.5) / 2)
    none = GreedyEvaluation(np.array([4]), np.array([100]), np.array([False]))
    assert np.isnan(none.steps_over_optimal) and none.reached_fraction == 0.0


def test_a_policy_straight_at_the_goal_is_optimal_and_a_wrong_one_is_not():
    env = NavigationEnv('s1')
    gx, gy = env.task.goal
    # two starts due west of the landmark, in open floor: east is the optimal policy
    pts = np.array([[gx - 2.6, gy], [gx - 3.1, gy]])
    opt = np.array([4, 5])  # ceil((d - 1 m radius) / 0.5 m)
    east = evaluate_greedy(Heading(0), env=env, starts=(pts, opt))
    assert east.reached.all() and list(east.steps) == [4, 5]
    assert east.within_10pct == 1.0 and east.median_ratio == 1.0
    # without the action mask or the loop guard: west presses into the interior wall until
    # the step limit
    west = evaluate_greedy(Heading(4), env=NavigationEnv('s1', action_mask=False),
                           starts=(pts, opt), loop_cell=0)
    assert not west.reached.any() and west.within_10pct == 0.0
    assert list(west.steps) == [env.task.max_steps] * 2


class SwingEast:
    """East towards the goal, except one step east of ``x0`` on the row ``y0``, where west
    beats east by a hair: greedy, the robot swings between two poses for ever. Second
    best everywhere: north-east."""

    n_actions = 8

    def __init__(self, x0, y0):
        self.x0, self.y0 = x0, y0

    def q_values(self, s, explore=False):
        q = np.zeros(8)
        q[0], q[1] = 1.0, 0.5
        if abs(s[0] - self.x0 - 0.5) < 0.2 and abs(s[1] - self.y0) < 0.1:
            q[4] = 1.01
        return q


def test_the_loop_guard_takes_a_swinging_greedy_policy_out_of_its_loop():
    env = NavigationEnv('s1', loop_cell=0)
    gx, gy = env.task.goal
    x0 = 0.5 * np.floor((gx - 3.1) / 0.5) + 0.25  # mid-cell for a 0.5 m guard
    pts, opt = np.array([[x0, gy]]), np.array([5])
    plain = evaluate_greedy(SwingEast(x0, gy), env=env, starts=(pts, opt))
    assert not plain.reached.any() and plain.steps[0] == env.task.max_steps
    guarded = evaluate_greedy(SwingEast(x0, gy), env=env, starts=(pts, opt), loop_cell=0.5)
    assert guarded.reached.all() and guarded.steps[0] <= 10
    assert (plain.loop_cell, guarded.loop_cell) == (0.0, 0.5)  # as the figures record it
    # the environment's option is the default
    by_env = evaluate_greedy(SwingEast(x0, gy), env=NavigationEnv('s1', loop_cell=0.5),
                             starts=(pts, opt), keep_paths=True)
    assert list(by_env.steps) == list(guarded.steps)
    assert by_env.paths[0][1][0] == pytest.approx(x0 + 0.5, abs=0.1)  # east, then back
    assert by_env.paths[0][2][0] == pytest.approx(x0, abs=0.1)
    with pytest.raises(ValueError, match='loop_cell'):
        NavigationEnv('s1', loop_cell=-0.1)


class Scrambled:
    """A stand-in policy whose preferences change from one 5 cm square to the next: any
    difference in what the robot sensed or where it stopped shows in its path."""

    n_actions = 8

    def q_values(self, s, explore=False):
        cell = np.floor(np.asarray(s, dtype=float) / 0.05).astype(np.int64)
        return np.random.default_rng([int(cell[0]) % 10007, int(cell[1]) % 10007]).random(8)


def test_a_rollout_depends_on_the_start_and_not_on_the_episodes_before_it():
    env = NavigationEnv('s1')
    pts, _ = evaluation_starts(env, 4, seed=5)
    starts = (pts, np.full(len(pts), 30))
    fresh = evaluate_greedy(Scrambled(), env=env, starts=starts, keep_paths=True)
    used = NavigationEnv('s1')
    for phase_steps in (3, 7):  # leave the sonar ring and the sim clock elsewhere
        used.reset(seed=phase_steps)
        for _ in range(phase_steps):
            used.step(int(used.action_space.sample()))
        assert used.world.time > 0
        again = evaluate_greedy(Scrambled(), env=used, starts=starts, keep_paths=True)
        assert list(again.steps) == list(fresh.steps)
        for a, b in zip(again.paths, fresh.paths):
            assert np.array_equal(a, b)
    # another place of the ring is another draw of the sensing, the same each time
    other = [evaluate_greedy(Scrambled(), env=used, starts=starts, keep_paths=True,
                             sonar_next=8) for _ in range(2)]
    assert all(np.array_equal(a, b) for a, b in zip(other[0].paths, other[1].paths))
    assert any(not np.array_equal(a, b) for a, b in zip(other[0].paths, fresh.paths))


def test_reset_options_are_checked():
    env = NavigationEnv('s1')
    with pytest.raises(ValueError, match=r"reset options \['where'\] unknown"):
        env.reset(options={'where': (3.0, 4.6, 0.0)})
    with pytest.raises(ValueError, match='sonar_next must be a transducer index in 0..15'):
        env.reset(options={'pose': (3.0, 4.6, 0.0), 'sonar_next': 16})
    env.reset(options={'pose': (3.0, 4.6, 0.0), 'sonar_next': 5})
    assert env.world.sonar_next == 5  # the whole ring fired at the reset: back where it was
