import numpy as np
import pytest
from rvmtd_core.control import Episode, LoopGuard, select_action
from stub_learners import LearnsNothing


class Swing:
    """Greedy values on a line of unit cells 0..5 (goal at 5) that hold a greedy policy
    in a loop: at cell 1 'left' (0) beats 'right' (1) by a hair, at cell 0 'right' wins."""

    n_actions = 2
    gamma = 1.0

    def q_values(self, s, explore=True):
        x = int(s[0])
        return np.array([1.0, 0.99]) if x == 1 else np.array([0.0, 1.0])


def _run(guard, start=1, max_steps=50):
    ep = Episode(Swing(), np.random.default_rng(0), learn=False, loop_guard=guard)
    x, a, visits = start, ep.begin([start]), []
    while a is not None:
        visits.append((x, a))
        x = max(0, x - 1) if a == 0 else x + 1
        a = ep.step(-1.0, [x], x == 5, ep.steps + 1 >= max_steps)
    return ep, visits


def test_the_guard_removes_what_was_taken_from_the_cell_and_never_everything():
    g = LoopGuard(0.5)
    ok = np.array([True, True, False, True])
    g.record([0.1, 0.2], 0)
    assert list(g.allowed([0.4, 0.45], ok)) == [False, True, False, True]  # same cell
    assert list(g.allowed([0.6, 0.2], ok)) == list(ok)  # the next cell east
    g.record([0.3, 0.3], 1)
    g.record([0.3, 0.3], 3)
    assert list(g.allowed([0.3, 0.3], ok)) == list(ok)  # all taken: the mask alone
    g.reset()
    assert list(g.allowed([0.1, 0.2], ok)) == list(ok)
    # one side per dimension; a longer state is cut to the dimensions given
    g = LoopGuard([1.0, 10.0])
    g.record([0.5, 5.0, 99.0], 2)
    assert not g.allowed([0.9, 9.0, -7.0], np.ones(4, bool))[2]
    assert g.allowed([1.1, 9.0, -7.0], np.ones(4, bool))[2]


@pytest.mark.parametrize('cell', [0, -1.0, float('nan'), float('inf'), [[1.0]], []])
def test_a_bad_cell_is_refused_by_name(cell):
    with pytest.raises(ValueError, match='loop guard cell'):
        LoopGuard(cell)


def test_select_action_records_its_choice_and_honours_the_guard():
    g = LoopGuard(1.0)
    rng = np.random.default_rng(0)
    assert select_action(Swing(), [1.0], 0.0, rng, guard=g) == 0
    assert select_action(Swing(), [1.5], 0.0, rng, guard=g) == 1  # 0 taken from cell 1
    assert g.taken == {(1,): {0, 1}}


def test_a_greedy_loop_times_out_and_the_guarded_episode_leaves_it():
    ep, visits = _run(None)
    assert ep.truncated and not ep.terminated and ep.steps == 50
    assert set(visits) == {(1, 0), (0, 1)}
    ep, visits = _run(LoopGuard(1.0))
    assert ep.terminated and ep.steps == 6  # 1 -> 0 -> 1 -> 2 .. 5
    assert len(visits) == len(set(visits))  # no (cell, action) twice
    # the guard forgets at each episode's start: the same episode again, the same path
    g = LoopGuard(1.0)
    assert _run(g)[1] == _run(g)[1]


class _Line:
    """The line of :class:`Swing` as an environment: cells 0..5, the goal at 5."""

    def __init__(self, guard=None):
        self.guard = guard

    def reset(self, seed=None):
        self.x = 1
        return np.array([1.0]), {}

    def step(self, a):
        self.x = max(0, self.x - 1) if a == 0 else self.x + 1
        return np.array([float(self.x)]), -1.0, self.x == 5, False, {}

    def training_loop_guard(self):
        return self.guard


class _SwingLearner(LearnsNothing, Swing):
    pass


def test_training_episodes_act_through_the_guard_the_environment_gives():
    from rvmtd_core.control import run_episode
    from rvmtd_core.experiment import training_guard

    rng = np.random.default_rng(0)
    assert training_guard(_Line()) is None and training_guard(object()) is None
    env = _Line(LoopGuard(1.0))
    res = run_episode(env, _SwingLearner(), rng, loop_guard=training_guard(env))
    assert res.terminated and res.steps == 6
    # without the guard the same training episode swings between cells 0 and 1
    plain = Episode(_SwingLearner(), rng)
    a, x = plain.begin([1.0]), 1
    for _ in range(50):
        x = max(0, x - 1) if a == 0 else x + 1
        a = plain.step(-1.0, [x], x == 5, False)
    assert not plain.terminated and x in (0, 1)


def test_the_navigation_environment_gives_its_training_guard_only_when_asked():
    from rvmtd_ros.nav_env import NavigationEnv

    assert NavigationEnv('s1').training_loop_guard() is None
    g = NavigationEnv('s1', train_loop_guard=True, loop_cell=0.25).training_loop_guard()
    assert isinstance(g, LoopGuard) and float(g.cell) == 0.25
    assert NavigationEnv('s1', train_loop_guard=True, loop_cell=0).training_loop_guard() is None


class _ShortLine(_Line):
    """:class:`_Line` truncated after 50 steps."""

    def reset(self, seed=None):
        self.t = 0
        return super().reset(seed)

    def step(self, a):
        self.t += 1
        s, r, term, _, info = super().step(a)
        return s, r, term, self.t >= 50, info


class _Greedy(_SwingLearner):
    """The swinging learner, acting greedily on its values in training or not."""

    def __init__(self, greedy):
        self.guards_training = greedy


def test_training_takes_the_greedy_guard_only_while_the_learner_acts_greedily():
    from rvmtd_core.control import run_episode
    from rvmtd_core.experiment import greedy_guard
    from rvmtd_ros.nav_env import NavigationEnv

    rng = np.random.default_rng(0)
    env = _ShortLine()
    for greedy, reached in ((True, True), (False, False)):
        res = run_episode(env, _Greedy(greedy), rng, greedy_guard=LoopGuard(1.0))
        assert res.terminated == reached, greedy
    # a guard the environment gives for all training wins; evaluation never takes it
    assert run_episode(env, _Greedy(False), rng, loop_guard=LoopGuard(1.0)).terminated
    ep = Episode(_Greedy(True), rng, learn=False, greedy_guard=LoopGuard(1.0))
    assert ep.loop_guard is None
    g = greedy_guard(NavigationEnv('s1', loop_cell=0.25))
    assert isinstance(g, LoopGuard) and float(g.cell) == 0.25
    assert greedy_guard(env) is None


def test_rvmtd_asks_for_the_training_guard_with_guard_training_or_when_it_exploits():
    from rvmtd_core.kernels import GaussianKernel, StateActionKernel, TableActionKernel
    from rvmtd_core.rvmtd import RVMTD

    k = StateActionKernel(GaussianKernel([1.0]), TableActionKernel(np.eye(2)))
    opts = dict(nu=0.1, optimistic_value=0.0, explore_goals=1, exploit_values='greedy')
    assert RVMTD(k, guard_training=True, **opts).guards_training
    plain = RVMTD(k, **opts)
    assert plain.exploring and not plain.guards_training
    plain.goals_ = 1  # the optimism has stopped: it exploits, through the guard
    assert not plain.exploring and plain.acts_greedily and plain.guards_training
