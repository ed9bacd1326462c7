"""Several robots' episodes at once on one learner (SharedLearner), and their count."""

import copy

import numpy as np
import pytest
from rvmtd_core.gptd import GPTD
from rvmtd_core.kernels import GaussianKernel, StateActionKernel, compass_action_kernel
from rvmtd_core.learner import SharedLearner
from rvmtd_core.rvmtd import RVMTD
from rvmtd_ros.agent import EpisodeCount


def _kernel():
    return StateActionKernel(GaussianKernel([1.0, 1.0]), compass_action_kernel())


def _episode(seed, steps, start, terminal=True):
    """A random walk of ``steps`` transitions in the plane, -1 a step."""
    rng = np.random.default_rng(seed)
    s = np.array(start, dtype=float)
    a = int(rng.integers(8))
    out = []
    for t in range(steps):
        s_next = s + rng.normal(scale=0.6, size=2)
        last = t == steps - 1
        a_next = None if last else int(rng.integers(8))
        out.append((s, a, -1.0, s_next, a_next, terminal and last, None))
        s, a = s_next, a_next
    return out


def _run(learner, episode):
    learner.begin_episode()
    for tr in episode:
        learner.update(*tr[:6], allowed_next=tr[6])
    learner.end_episode()


def _interleave(shared, episodes):
    """Each episode on a view of its own, their steps taken in turn."""
    views = [shared.view() for _ in episodes]
    for v in views:
        v.begin_episode()
    for t in range(max(len(e) for e in episodes)):
        for v, e in zip(views, episodes):
            if t < len(e):
                v.update(*e[t][:6], allowed_next=e[t][6])
                if t == len(e) - 1:
                    v.end_episode()


@pytest.mark.parametrize('make', [
    lambda: RVMTD(_kernel(), nu=0.3, targets='joint', refit_every=5),
    lambda: RVMTD(_kernel(), nu=0.3, refit_every=5),
    lambda: RVMTD(_kernel(), nu=0.3, targets='paper'),
    lambda: GPTD(_kernel(), nu=0.3),
])
def test_one_robot_through_a_view_is_the_learner_itself(make):
    direct, shared = make(), make()
    view = SharedLearner(shared).view()
    for k in range(3):
        ep = _episode(k, 12, (k, 0.0), terminal=k != 1)
        _run(direct, ep)
        _run(view, ep)
    a, b = direct.get_arrays(), shared.get_arrays()
    assert set(a) == set(b)
    for name in a:
        assert np.array_equal(a[name], b[name]), name
    assert view.dictionary_size == shared.dictionary_size and view.method == shared.method


def test_interleaved_episodes_commit_the_rows_of_the_same_episodes_run_one_after_the_other():
    """Joint targets commit each episode's rows at its end; over a dictionary that no longer
    grows, and without forgetting, two robots' interleaved episodes leave exactly the rows
    the same episodes leave run in turn."""
    base = RVMTD(_kernel(), nu=0.3, targets='joint', refit_every=4, forget=1.0,
                 max_dictionary=15)
    _run(base, _episode(9, 60, (0.0, 0.0)))  # fills the dictionary
    assert base.dictionary.full
    eps = [_episode(1, 17, (0.5, 0.5)), _episode(2, 11, (-1.0, 2.0), terminal=False)]
    seq, inter = copy.deepcopy(base), copy.deepcopy(base)
    for e in eps:
        _run(seq, e)
    _interleave(SharedLearner(inter), eps)
    a, b = seq.strategy.stats_, inter.strategy.stats_
    for name in ('C', 'd', 'G', 'b', 'e'):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), atol=1e-9, err_msg=name)
    assert (a.yy, a.n, a.ysum) == pytest.approx((b.yy, b.n, b.ysum))
    assert inter.episodes_ == seq.episodes_ == base.episodes_ + 2


@pytest.mark.parametrize('make', [
    lambda: RVMTD(_kernel(), nu=0.2, targets='joint', refit_every=3),
    lambda: RVMTD(_kernel(), nu=0.2, targets='lambda', refit_every=3),
    lambda: GPTD(_kernel(), nu=0.2),
])
def test_an_episode_follows_the_entries_another_robot_adds_meanwhile(make):
    learner = make()
    shared = SharedLearner(learner)
    # far apart: each robot's steps add entries while the other's episode is in progress
    eps = [_episode(3, 15, (0.0, 0.0)), _episode(4, 15, (30.0, 30.0), terminal=False),
           _episode(5, 9, (-30.0, 10.0))]
    _interleave(shared, eps)
    n = learner.dictionary_size
    assert n > 20
    near = [learner.dictionary.states_[:, 0] < 15, learner.dictionary.states_[:, 0] > 15]
    assert all(m.any() for m in near)  # entries of more than one robot
    assert learner.episodes_ == 3
    Q = learner.q_values_batch(np.array([[0.0, 0.0], [30.0, 30.0], [-30.0, 10.0]]),
                               explore=False)
    assert np.isfinite(Q).all()
    if isinstance(learner, GPTD):
        assert learner.alpha_.shape == (n,) and learner.C_.shape == (n, n)
    else:  # the last episode's end took in every entry, the others' too
        assert learner.strategy.stats_.size == n


def test_a_gptd_episode_extends_its_kernel_vector_by_the_entries_added_meanwhile():
    learner = GPTD(_kernel(), nu=0.2)
    shared = SharedLearner(learner)
    a, b = shared.view(), shared.view()
    ea, eb = _episode(6, 4, (0.0, 0.0)), _episode(7, 6, (20.0, 0.0))
    a.begin_episode()
    b.begin_episode()
    a.update(*ea[0][:6])
    m = learner.dictionary_size
    for tr in eb[:4]:
        b.update(*tr[:6])
    assert learner.dictionary_size > m  # b added entries while a was set aside
    a.update(*ea[1][:6])
    s_next, a_next = ea[1][3], ea[1][4]
    want = learner.dictionary.features(s_next[None, :], np.array([a_next]))[0]
    np.testing.assert_allclose(a._state.ep['k_prev'], want, atol=1e-12)
    assert a._state.ep['c'].size == learner.dictionary_size


def test_gptd_takes_interleaved_episodes_as_the_same_episodes_run_one_after_the_other():
    """GPTD's recursion carries terms of an episode's previous step; run interleaved on
    one model they go stale. Each episode runs on a private copy and goes through the
    shared model at its end: over a dictionary that no longer grows, exactly the
    sequential result, in the order the episodes ended."""
    base = GPTD(_kernel(), nu=0.3, max_dictionary=15)
    _run(base, _episode(9, 60, (0.0, 0.0)))
    assert base.dictionary.full
    eps = [_episode(1, 17, (0.5, 0.5)), _episode(2, 11, (-1.0, 2.0), terminal=False)]
    seq, inter = copy.deepcopy(base), copy.deepcopy(base)
    for e in eps[::-1]:  # the shorter one ends first
        _run(seq, e)
    _interleave(SharedLearner(inter), eps)
    np.testing.assert_allclose(inter.alpha_, seq.alpha_, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(inter.C_, seq.C_, rtol=1e-9, atol=1e-12)
    assert inter.episodes_ == seq.episodes_


def test_a_gptd_robot_acts_on_its_own_steps_and_the_others_see_them_at_its_end():
    learner = GPTD(_kernel(), nu=0.3)
    shared = SharedLearner(learner)
    a, b, c = shared.view(), shared.view(), shared.view()
    x = np.array([0.5, 0.0])
    for v in (a, b, c):
        v.begin_episode()
    for tr in _episode(11, 8, (0.0, 0.0)):
        a.update(*tr[:6])
    before = learner.q_values(x)
    assert not np.allclose(a.q_values(x), before)  # a learned from its own steps at once
    np.testing.assert_array_equal(b.q_values(x), before)  # the others not yet
    c.abort_episode()
    mine = a.q_values(x)
    a.end_episode()
    after = learner.q_values(x)
    # the shared model took a's episode: what a had learned, up to the ALD approximation
    # (an entry a's steps added is met as one already there)
    np.testing.assert_allclose(after, mine, rtol=1e-6, atol=1e-6)
    assert not np.allclose(after, before)
    np.testing.assert_array_equal(b.q_values(x), before)  # b still on its start's model
    b.abort_episode()
    np.testing.assert_array_equal(learner.q_values(x), after)  # an aborted episode: nothing
    assert learner.episodes_ == 1 and learner.alpha_.size == learner.dictionary_size


def test_an_aborted_view_drops_only_its_own_episode():
    learner = RVMTD(_kernel(), nu=0.3, refit_every=0)
    shared = SharedLearner(learner)
    a, b = shared.view(), shared.view()
    a.begin_episode()
    b.begin_episode()
    for tr in _episode(8, 5, (0.0, 0.0)):
        a.update(*tr[:6])
        b.update(*tr[:6])
    a.abort_episode()
    assert a._state is None and b._state is not None
    b.end_episode()
    assert learner.episodes_ == 1
    assert learner.swap_episode(None) is None  # nothing was left in the learner itself


def test_episodes_are_numbered_in_the_order_they_end_over_all_robots():
    count = EpisodeCount(done=4, per_robot={'0': 3, '1': 1})
    assert [count.finish(r) for r in (1, 0, 1, 2)] == [5, 6, 7, 8]
    assert count.done == 8
    assert count.per_robot == {0: 4, 1: 3, 2: 1}
    assert EpisodeCount(**{'done': 8, 'per_robot': count.state()['per_robot']}).per_robot \
        == count.per_robot


def test_results_files_from_before_the_robot_column_stay_readable_and_aligned(tmp_path):
    from rvmtd_core.results import RESULT_COLUMNS, append_result, read_results, read_results_strict

    old = tmp_path / 'old.csv'
    columns = [c for c in RESULT_COLUMNS if c != 'robot']
    old.write_text(','.join(columns) + '\n' + 'rvmtd,nav-s1,0,1,4,-3.0,3,,0.1,,timeout,,\n')
    append_result(str(old), {'method': 'rvmtd', 'env': 'nav-s1', 'seed': 0, 'episode': 2,
                             'steps': 5, 'return': -4.0, 'dictionary_size': 4,
                             'wall_s': 0.2, 'robot': 1})
    rows = read_results_strict(str(old))
    assert [r['episode'] for r in rows] == ['1', '2'] and rows[1]['steps'] == '5'
    assert 'robot' not in rows[1]  # the old file keeps its own columns
    new = tmp_path / 'new.csv'
    append_result(str(new), {'method': 'rvmtd', 'env': 'nav-s1', 'seed': 0, 'episode': 1,
                             'steps': 5, 'return': -4.0, 'dictionary_size': 4,
                             'wall_s': 0.2, 'robot': 3})
    assert read_results(str(new))[0]['robot'] == '3'


def test_a_joint_refit_within_an_episode_takes_every_robots_rows_so_far():
    """Joint targets refit within an episode on the committed rows and the episode's own;
    with several robots, on every episode's in progress (anchored at each one's latest
    pair), so a robot acts on what all of them have seen, not on the last refitter's."""
    from rvmtd_core.rvmtd import RowStatistics

    learner = RVMTD(_kernel(), nu=0.2, targets='joint', refit_every=1)
    shared = SharedLearner(learner)
    a, b = shared.view(), shared.view()
    _run(a, _episode(20, 6, (0.0, 0.0)))  # some committed rows
    ea, eb = _episode(21, 7, (1.0, 0.0), terminal=False), _episode(22, 5, (8.0, 8.0))
    a.begin_episode()
    b.begin_episode()
    for tr in eb:
        b.update(*tr[:6])  # b's rows, its dictionary entries far from a's
    for tr in ea[:-1]:
        a.update(*tr[:6])  # a adds entries after b's last step: b's rows must follow
    seen = {}
    fit = learner.rvm.fit_gram

    def capture(G, bb, yy, n, ysum, warm_start=False):
        seen.update(G=G.copy(), b=bb.copy(), yy=yy, n=n)
        return fit(G, bb, yy, n, ysum, warm_start=warm_start)
    learner.rvm.fit_gram = capture
    a.update(*ea[-1][:6])  # the refit
    K = learner.dictionary.K_
    M = K.shape[0]
    st = learner.strategy
    want = copy.deepcopy(st.stats_)
    want.grow(K)
    for ep in (a._state, b._state):
        want.commit(RowStatistics.from_rows(*st.rows(ep, M), K), 0, 1.0)
    np.testing.assert_allclose(seen['G'], want.G, atol=1e-8)
    np.testing.assert_allclose(seen['b'], want.b, atol=1e-8)
    assert seen['n'] == pytest.approx(want.n) and seen['yy'] == pytest.approx(want.yy)
    # committed 6; a: 7 steps anchored at its last (6 rows); b: 5, its last terminal (5)
    assert want.n == 6 + 6 + 5
