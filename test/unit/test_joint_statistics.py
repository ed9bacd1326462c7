"""The joint targets' running sums against the rows rebuilt from the episode's steps."""

import numpy as np
import pytest
from rvmtd_core.control import run_episode
from rvmtd_core.gptd import GPTD
from rvmtd_core.kernels import (
    GaussianKernel,
    StateActionKernel,
    TableActionKernel,
    discrete_action_kernel,
)
from rvmtd_core.persistence import load_model, save_model
from rvmtd_core.rvmtd import RVMTD, RowStatistics, whiten

FIELDS = ('C', 'd', 'G', 'b', 'e', 'yy', 'n', 'ysum')


def _assert_same(got, want, rtol=1e-9):
    for name in FIELDS:
        g, w = np.asarray(getattr(got, name)), np.asarray(getattr(want, name))
        assert g.shape == w.shape, name
        scale = max(1.0, float(np.abs(w).max(initial=0.0)))
        assert np.abs(g - w).max(initial=0.0) <= rtol * scale, name


def _rebuilt(model, ep, terminal):
    """The rows by their definition and ``RowStatistics.from_rows`` on them: ``c_t`` with
    the discounted return ``G_t`` (terminal), else ``c_t - gamma^{L-t} c_L`` with the
    partial return from ``t`` to ``L`` for ``t < L``."""
    K = model.dictionary.K_
    g = model.config.gamma
    coef = ep.coef_matrix(K.shape[0])
    R = np.asarray(ep.rewards, dtype=float)
    T = R.size
    if terminal:
        y = [sum(g ** (j - t) * R[j] for j in range(t, T)) for t in range(T)]
        return RowStatistics.from_rows(coef, np.array(y), K)
    L = T - 1
    A = np.array([coef[t] - g ** (L - t) * coef[L] for t in range(L)]).reshape(L, coef.shape[1])
    y = np.array([sum(g ** (j - t) * R[j] for j in range(t, L)) for t in range(L)])
    return RowStatistics.from_rows(A, y, K)


def _kernel():
    return StateActionKernel(GaussianKernel([0.5, 0.5]), discrete_action_kernel(3))


@pytest.mark.parametrize('gamma', [0.99, 0.9, 1.0])
def test_running_sums_equal_the_rebuilt_statistics_at_every_step(gamma):
    """Random walks whose pairs enter the dictionary mid-episode; after each step the sums
    give the statistics of the anchored rows and, as if the episode ended there in a
    terminal state, of its discounted returns, alone and added to the committed rows'."""
    rng = np.random.default_rng(7)
    # refits within the episode keep the sums; none falls due within these episodes
    L = RVMTD(_kernel(), nu=0.05, gamma=gamma, targets='joint', refit_every=1000,
              forget=0.99)
    strategy = L.strategy
    grew_mid_episode = 0
    for episode in range(6):
        terminal_end = episode % 2 == 0
        T = int(rng.integers(1, 40))
        s = rng.normal(size=2)
        L.begin_episode()
        for t in range(T):
            size = len(L.dictionary)
            terminal = terminal_end and t == T - 1
            s_next = s + 0.4 * rng.normal(size=2)
            L.update(s, int(rng.integers(3)), float(rng.normal()), s_next, None, terminal)
            grew_mid_episode += t > 0 and len(L.dictionary) > size
            ep = L._episode
            assert ep.sums.size == len(L.dictionary)
            base = strategy.statistics(L.dictionary.K_)  # the committed rows
            for as_terminal in (False, True):
                want = _rebuilt(L, ep, as_terminal)
                _assert_same(ep.sums.statistics(as_terminal), want)
                G, b, yy, n, ysum = ep.sums.fit_terms(as_terminal, base)
                _assert_same(RowStatistics(want.C, want.d, G, b, yy, n, ysum, want.e),
                             RowStatistics(want.C, want.d, base.G + want.G, base.b + want.b,
                                           base.yy + want.yy, base.n + want.n,
                                           base.ysum + want.ysum, want.e))
            _assert_same(strategy.episode_statistics(L, ep), _rebuilt(L, ep, terminal))
            s = s_next
        L.end_episode()
    assert grew_mid_episode > 10


def test_without_sums_the_rows_are_rebuilt():
    """With ``incremental`` off (the reference path) an episode keeps no sums and its rows
    are rebuilt."""
    rng = np.random.default_rng(1)
    L = RVMTD(_kernel(), nu=0.05, gamma=0.95, targets='joint', refit_every=0)
    L.strategy.incremental = False
    L.begin_episode()
    assert L._episode.sums is None
    for _ in range(5):
        L.update(rng.normal(size=2), 0, -1.0, rng.normal(size=2), 0, False)
    ep = L._episode
    _assert_same(L.strategy.episode_statistics(L, ep), _rebuilt(L, ep, False))


class _CutChain:
    """States 0..n-1 on a line, the one action moving right, -1 a step: terminal at ``n``,
    cut off after ``limit`` steps."""

    def __init__(self, n=30, limit=12, seed=2):
        self.n, self.limit = n, limit
        self.rng = np.random.default_rng(seed)

    def reset(self, seed=None):
        self.i, self.t = int(self.rng.integers(0, self.n)), 0
        return np.array([float(self.i)]), {}

    def step(self, a):
        self.i += 1
        self.t += 1
        done = self.i >= self.n
        return np.array([float(self.i)]), -1.0, done, not done and self.t >= self.limit, {}


def _chain_run(incremental, episodes=20):
    k = StateActionKernel(GaussianKernel([0.3]), TableActionKernel([[1.0]]))
    L = RVMTD(k, nu=1e-2, gamma=0.9, targets='joint', refit_every=1, forget=0.99)
    L.strategy.incremental = incremental
    env = _CutChain()
    rng = np.random.default_rng(0)
    outcomes = [run_episode(env, L, rng, 0.0) for _ in range(episodes)]
    return L, outcomes, L.q_values_batch(np.linspace(0, 30, 61).reshape(-1, 1), explore=False)


def test_learning_with_the_sums_equals_learning_with_rebuilt_rows():
    """Refitted at every step (the navigation setting), episodes terminal and cut off: the
    same episodes, committed statistics and values as with the rows rebuilt. (The fast RVM
    can amplify rounding differences in its input by many orders of magnitude on
    ill-conditioned dictionaries; this task is one where it does not.)"""
    new, new_eps, new_q = _chain_run(True)
    old, old_eps, old_q = _chain_run(False)
    ends = [(e.steps, e.terminated, e.truncated) for e in old_eps]
    assert [(e.steps, e.terminated, e.truncated) for e in new_eps] == ends
    assert {True, False} <= {t for _, t, _ in ends}  # both endings occurred
    assert len(new.dictionary) == len(old.dictionary) > 20
    assert new.relevance_vectors == old.relevance_vectors > 0
    _assert_same(new.strategy.stats_, old.strategy.stats_)
    assert np.abs(new_q - old_q).max() <= 1e-10 * np.abs(old_q).max()


def test_whiten_gives_gptds_noise_covariance():
    """``W^T W = (I + g g^T)^{-1}`` for the anchored rows' discounts ``g``."""
    g = 0.9 ** np.arange(6, 0, -1)
    A, y = np.eye(6), np.zeros(6)
    W, _ = whiten(A, y, g)
    np.testing.assert_allclose(W.T @ W, np.linalg.inv(np.eye(6) + np.outer(g, g)), atol=1e-12)


def test_whitened_running_sums_equal_the_whitened_rebuilt_rows():
    """With GPTD's noise the anchored rows' statistics from the sums are those of the
    rebuilt rows whitened, alone and added to the committed rows'."""
    rng = np.random.default_rng(3)
    L = RVMTD(_kernel(), nu=0.05, gamma=0.95, targets='joint', refit_every=1000,
              forget=0.99, anchored_noise='gptd')  # sums kept, no refit falls due
    checked = 0
    for _episode in range(4):
        T = int(rng.integers(3, 30))
        s = rng.normal(size=2)
        L.begin_episode()
        for t in range(T):
            s_next = s + 0.4 * rng.normal(size=2)
            L.update(s, int(rng.integers(3)), float(rng.normal()), s_next, None, False)
            ep = L._episode
            K = L.dictionary.K_
            if ep.steps > 1:
                plain = _rebuilt(L, ep, False)
                coef = ep.coef_matrix(K.shape[0])
                gam = L.config.gamma
                disc = gam ** np.arange(ep.steps - 1, 0, -1)
                R = np.asarray(ep.rewards)
                y = np.array([sum(gam ** (j - t) * R[j] for j in range(t, ep.steps - 1))
                              for t in range(ep.steps - 1)])
                A = coef[:-1] - disc[:, None] * coef[-1]
                want = RowStatistics.from_rows(*whiten(A, y, disc), K)
                assert abs(want.yy - plain.yy) > 1e-9  # the whitening changes the rows
                _assert_same(ep.sums.statistics(False, gptd_noise=True), want)
                _assert_same(L.strategy.episode_statistics(L, ep), want)
                base = L.strategy.statistics(K)
                G, b, yy, n, ysum = ep.sums.fit_terms(False, base, gptd_noise=True)
                np.testing.assert_allclose(G, base.G + want.G, rtol=1e-9, atol=1e-9)
                np.testing.assert_allclose(b, base.b + want.b, rtol=1e-9, atol=1e-9)
                np.testing.assert_allclose([yy, n, ysum], [base.yy + want.yy,
                                           base.n + want.n, base.ysum + want.ysum], atol=1e-9)
                checked += 1
            s = s_next
        L.end_episode()
    assert checked > 20


@pytest.mark.parametrize('noise, close', [('gptd', True), ('white', False)])
def test_dense_fit_of_the_rows_with_gptds_noise_is_gptds_posterior_mean(noise, close):
    """GPTD (Monte-Carlo noise ``sigma^2 H H^T``) and the GP posterior mean over the joint
    rows of the same episodes, terminal and cut off, with the same dictionary threshold:
    the same values with ``anchored_noise='gptd'``; with white noise on the anchored
    rows (and the last reward of a cut-off episode unused) they differ."""
    kernel = StateActionKernel(GaussianKernel([1.0, 1.0]), discrete_action_kernel(4))
    gptd = GPTD(kernel, nu=0.1, gamma=0.95, sigma=1.0)
    joint = RVMTD(kernel, nu=0.1, gamma=0.95, targets='joint', forget=1.0, refit_every=0,
                  anchored_noise=noise)
    rng = np.random.default_rng(0)
    for episode in range(20):
        s, a = rng.uniform(0, 4, 2), int(rng.integers(4))
        T = int(rng.integers(5, 25))
        for learner in (gptd, joint):
            learner.begin_episode()
        for t in range(T):
            s2, a2 = np.clip(s + rng.normal(0, 0.4, 2), 0, 4), int(rng.integers(4))
            terminal = t == T - 1 and episode % 2 == 0
            for learner in (gptd, joint):
                learner.update(s, a, -1.0, s2, None if terminal else a2, terminal)
            s, a = s2, a2
        for learner in (gptd, joint):
            learner.end_episode()
    st, K = joint.strategy.stats_, joint.dictionary.K_
    joint.rvm.relevant_ = np.arange(K.shape[0])
    joint.rvm.weights_ = np.linalg.solve(st.G + K, st.b)  # noise variance sigma^2 = 1
    joint._publish_model()
    S, A = rng.uniform(0, 4, (200, 2)), rng.integers(0, 4, 200)
    gap = np.abs(gptd.predict(S, A) - joint.predict(S, A)).max()
    if close:
        assert len(joint.dictionary) == len(gptd.dictionary)
        assert gap < 1e-8
    else:
        assert gap > 0.05


def _assert_same_apart_from(got, got_share, want, want_share):
    """``got`` less its share ``got_share`` equals ``want`` less ``want_share``."""
    for name in ('C', 'G', 'b', 'd', 'e', 'yy', 'n', 'ysum'):
        np.testing.assert_allclose(getattr(got, name) - getattr(got_share, name),
                                   getattr(want, name) - getattr(want_share, name),
                                   rtol=1e-9, atol=1e-9, err_msg=name)


def _feed_cut_episodes(defer=True, read_every=0, **options):
    """A fixed stream of random-walk episodes, some terminal, with cuts at novel pairs.

    :param defer: the cuts' rows wait until the statistics are read (the default), or are
        committed at once. :param read_every: read the statistics every this many steps
        of an episode (0: never), which commits the cuts waiting."""
    options = {'optimistic_cut': True, 'refit_every': 3, **options}
    L = RVMTD(_kernel(), nu=0.05, gamma=0.95, targets='joint', optimistic_value=0.0,
              novelty='visits', **options)
    L.strategy.defer_cuts = defer
    rng = np.random.default_rng(11)
    for episode in range(8):
        s = rng.normal(size=2)
        L.begin_episode()
        T = int(rng.integers(5, 30))
        for t in range(T):
            s_next = s + 0.3 * rng.normal(size=2)
            L.update(s, int(rng.integers(3)), -1.0, s_next, None, t == T - 1 and episode % 3 == 0)
            if read_every and t % read_every == read_every - 1:
                assert L.strategy.stats_.n > 0
            s = s_next
        L.end_episode()
    return L


def test_cut_rows_age_by_their_own_forgetting():
    """With ``cut_forget`` the committed rows are the whole episodes' rows, aged by
    ``forget``, plus the cut rows, aged by ``cut_forget``: the non-cut share is the same
    whatever the cut rows' forgetting, and ``cut_forget=forget`` is the single memory."""
    kept = _feed_cut_episodes(forget=1.0, cut_forget=1.0)
    aged = _feed_cut_episodes(forget=1.0, cut_forget=0.9)
    K = kept.dictionary.K_
    np.testing.assert_allclose(aged.dictionary.K_, K)
    cuts_kept, cuts_aged = (L.strategy.share_statistics('cut', K) for L in (kept, aged))
    assert cuts_kept.n > cuts_aged.n > 0  # some cut rows, aged in one of the two
    _assert_same_apart_from(aged.strategy.stats_, cuts_aged, kept.strategy.stats_, cuts_kept)
    single, split = _feed_cut_episodes(forget=0.97), _feed_cut_episodes(forget=0.97,
                                                                          cut_forget=0.97)
    _assert_same(split.strategy.stats_, single.strategy.stats_)
    np.testing.assert_allclose(split.predict(np.zeros((1, 2)), [0]),
                               single.predict(np.zeros((1, 2)), [0]), rtol=1e-9)


def test_cut_rows_persist(tmp_path):
    """A model file keeps the cut rows' share: a learner loaded from it commits the next
    episode as the original does."""
    L = _feed_cut_episodes(forget=1.0, cut_forget=0.9)
    path = tmp_path / 'model.npz'
    save_model(path, L)
    M, _ = load_model(path)
    _assert_same(M.strategy.cut_stats_, L.strategy.cut_stats_)
    for learner in (L, M):
        learner.begin_episode()
        for t in range(12):
            learner.update(np.array([0.1 * t, 0.0]), t % 3, -1.0, np.array([0.1 * t + 0.1, 0.0]),
                           None, False)
        learner.end_episode()
    _assert_same(M.strategy.stats_, L.strategy.stats_)
    _assert_same(M.strategy.cut_stats_, L.strategy.cut_stats_)


def test_cut_forget_without_the_cut_changes_nothing():
    """Without ``optimistic_cut`` there are no cut rows, so ``cut_forget`` (a default of the
    navigation preset) is accepted and the learner is the one without it."""
    plain = _feed_cut_episodes(forget=0.97, optimistic_cut=False)
    split = _feed_cut_episodes(forget=0.97, optimistic_cut=False, cut_forget=0.5)
    assert split.strategy.share_statistics('cut', split.dictionary.K_).n == 0
    _assert_same(split.strategy.stats_, plain.strategy.stats_)
    np.testing.assert_allclose(split.predict(np.zeros((1, 2)), [0]),
                               plain.predict(np.zeros((1, 2)), [0]), rtol=1e-9)


@pytest.mark.parametrize('cut_forget', [None, 0.95])
def test_terminal_episodes_rows_age_by_their_own_forgetting(cut_forget):
    """With ``goal_forget`` the terminal episodes' rows form a share of their own: the
    rest is the same whatever their forgetting, ``goal_forget=forget`` is the single
    memory, and the share is kept in a model file."""
    opts = {} if cut_forget is None else {'cut_forget': cut_forget}
    kept = _feed_cut_episodes(forget=0.97, goal_forget=1.0, **opts)
    aged = _feed_cut_episodes(forget=0.97, goal_forget=0.9, **opts)
    K = kept.dictionary.K_
    goals_kept, goals_aged = (L.strategy.share_statistics('goal', K) for L in (kept, aged))
    assert goals_kept.n > goals_aged.n > 0  # some terminal rows, aged in one of the two
    _assert_same_apart_from(aged.strategy.stats_, goals_aged, kept.strategy.stats_,
                            goals_kept)
    single = _feed_cut_episodes(forget=0.97, **opts)
    split = _feed_cut_episodes(forget=0.97, goal_forget=0.97, **opts)
    _assert_same(split.strategy.stats_, single.strategy.stats_)
    assert not np.allclose(kept.strategy.stats_.b, single.strategy.stats_.b)


def test_terminal_rows_share_persists(tmp_path):
    L = _feed_cut_episodes(forget=0.97, goal_forget=1.0)
    path = tmp_path / 'model.npz'
    save_model(path, L)
    M, _ = load_model(path)
    K = L.dictionary.K_
    _assert_same(M.strategy.share_statistics('goal', K), L.strategy.share_statistics('goal', K))
    with pytest.raises(ValueError, match="goal_forget needs targets='joint'"):
        RVMTD(_kernel(), targets='lambda', goal_forget=0.9)


@pytest.mark.parametrize('weight', [0.0, 1.0, 0.3])
def test_scaled_add_in_place_is_the_weighted_sum_and_leaves_the_other_alone(weight):
    rng = np.random.default_rng(4)
    K = np.eye(5) + 0.1
    mine = RowStatistics.from_rows(rng.normal(size=(7, 5)), rng.normal(size=7), K)
    other = RowStatistics.from_rows(rng.normal(size=(3, 5)), rng.normal(size=3), K)
    before = {name: np.array(getattr(mine, name)) for name in FIELDS}
    other_before = {name: np.array(getattr(other, name)) for name in FIELDS}
    G_array = mine.G
    mine.scaled_add(0.9, other, weight)
    for name in FIELDS:
        want = 0.9 * before[name] + weight * other_before[name]
        assert np.array_equal(np.asarray(getattr(mine, name)), want), name
        assert np.array_equal(np.asarray(getattr(other, name)), other_before[name]), name
    assert mine.G is G_array  # rescaled where it lies, no new M x M array


def test_statistics_read_from_arrays_do_not_share_the_callers_arrays():
    rng = np.random.default_rng(5)
    K = np.eye(4)
    arrays = RowStatistics.from_rows(rng.normal(size=(6, 4)), rng.normal(size=6),
                                     K).to_arrays('rows_')
    kept = {k: v.copy() for k, v in arrays.items()}
    stats = RowStatistics.from_arrays(arrays, 'rows_', 4)
    stats.scaled_add(0.5, stats.plus(stats), 1.0)
    for k, v in arrays.items():
        assert np.array_equal(v, kept[k]), k


def _feed_penalised(penalty, **options):
    """Random-walk episodes where every fourth step costs ``penalty`` instead of -1."""
    L = RVMTD(_kernel(), nu=0.05, gamma=0.95, targets='joint', refit_every=3, **options)
    rng = np.random.default_rng(12)
    for episode in range(6):
        s = rng.normal(size=2)
        L.begin_episode()
        for t in range(20):
            s_next = s + 0.3 * rng.normal(size=2)
            L.update(s, int(rng.integers(3)), penalty if t % 4 == 3 else -1.0, s_next, None,
                     t == 19 and episode % 2 == 0)
            s = s_next
        L.end_episode()
    return L


def test_reward_floor_is_the_learner_fed_the_floored_rewards():
    S = np.random.default_rng(13).normal(size=(6, 2))
    floored = _feed_penalised(-100.0, reward_floor=-10.0).predict(S, [0] * 6)
    np.testing.assert_allclose(floored, _feed_penalised(-10.0).predict(S, [0] * 6),
                               rtol=1e-9, atol=1e-9)
    assert not np.allclose(floored, _feed_penalised(-100.0).predict(S, [0] * 6), atol=1e-3)


def test_floor_table_adds_the_clipped_part_per_cell_and_action_to_the_acted_on_values(
        tmp_path):
    plain = _feed_penalised(-100.0, reward_floor=-10.0)
    table = _feed_penalised(-100.0, reward_floor=-10.0, floor_cell=0.5)
    S = np.random.default_rng(13).normal(size=(6, 2))
    # the model is fitted to the floored rewards either way
    np.testing.assert_allclose(table.predict(S, [0] * 6), plain.predict(S, [0] * 6),
                               rtol=1e-9, atol=1e-9)
    # the table: per pair, the sum of (reward - floor) below the floor over its tries
    side = 0.5 * np.sqrt(table.kernel.state_kernel.variances)
    entries = [(key, a, v) for (key, a), v in table.floor_table_.items()]
    assert any(v[0] < 0 for _, _, v in entries) and any(v[0] == 0 for _, _, v in entries)
    assert all(v[0] % -90.0 == 0 and v[1] >= 1 for _, _, v in entries)
    key, a, (total, tries) = min(entries, key=lambda e: e[2][0] / e[2][1])
    s = (np.array(key) + 0.5) * side
    acted = table.q_values(s)
    model = table.values_batch(s[None])[0]
    assert acted[a] - model[a] == pytest.approx(total / tries)
    assert total / tries <= -90.0 / tries < 0
    # a cell nobody was in gets nothing added
    far = np.array([50.0, 50.0])
    np.testing.assert_array_equal(table.q_values(far), table.values_batch(far[None])[0])
    save_model(tmp_path / 'm.npz', table)
    loaded, _ = load_model(tmp_path / 'm.npz')
    assert loaded.floor_table_ == table.floor_table_
    np.testing.assert_allclose(loaded.q_values(s), acted)


def test_floor_table_keeps_nothing_without_a_floor_and_needs_a_sound_file(tmp_path):
    assert _feed_penalised(-100.0, floor_cell=0.5).floor_table_ == {}
    L = _feed_penalised(-100.0, reward_floor=-10.0, floor_cell=0.5)
    arrays = L.get_arrays()
    arrays['floor_tries'] = np.zeros_like(arrays['floor_tries'])
    with pytest.raises(ValueError, match='floor table'):
        L.set_arrays(arrays)


def test_kbrl_greedy_values_are_the_fixed_point_of_the_true_rewards(tmp_path):
    from rvmtd_core.kbrl import KBRLValues

    L = _feed_penalised(-100.0, reward_floor=-10.0, greedy_values='kbrl', kbrl_variance=0.2)
    plain = _feed_penalised(-100.0, reward_floor=-10.0)
    store = L.greedy_kbrl_.store
    assert len(store) == 120 and plain.greedy_kbrl_ is None
    assert store.arrays()[2].min() == -100.0  # the reward before the floor
    S = store.arrays()[0]
    X = np.vstack([S[:5] + 0.01, [[40.0, 40.0]]])  # near the data, and far from it
    # kbrl_variance is relative to the state kernel's variances (0.5 here)
    fixed = KBRLValues(store, L.gamma, 0.2 * 0.5, L.config.kbrl_min_mass,
                       unknown='ignore', tol=1e-9, max_iter=20000).q_values(X, np.nan)
    greedy = L.q_values_batch(X, explore=False)
    known = ~np.isnan(fixed)
    assert known[:5].any() and not known[5].any()
    np.testing.assert_allclose(greedy[known], fixed[known], atol=5e-3)
    # unknown pairs: the model's own greedy values, as without the option
    model = plain.q_values_batch(X, explore=False)
    np.testing.assert_allclose(greedy[~known], model[~known], rtol=1e-9, atol=1e-9)
    # training acts on the model as without the option
    np.testing.assert_allclose(L.q_values_batch(X), plain.q_values_batch(X), atol=1e-9)
    save_model(tmp_path / 'm.npz', L)
    loaded, _ = load_model(tmp_path / 'm.npz')
    np.testing.assert_allclose(loaded.q_values_batch(X, explore=False), greedy, atol=1e-6)


def test_gptd_kbrl_greedy_values_where_known_and_its_own_elsewhere(tmp_path):
    from rvmtd_core.kbrl import KBRLValues

    def feed(**options):
        L = GPTD(_kernel(), nu=0.05, gamma=0.95, **options)
        rng = np.random.default_rng(3)
        for _ in range(4):
            s = rng.normal(size=2)
            L.begin_episode()
            for t in range(15):
                s_next = s + 0.3 * rng.normal(size=2)
                L.update(s, int(rng.integers(3)), -1.0, s_next, None, t == 14)
                s = s_next
            L.end_episode()
        return L

    L, plain = feed(greedy_values='kbrl', kbrl_variance=0.2), feed()
    X = np.vstack([L.greedy_kbrl_.store.arrays()[0][:4], [[40.0, 40.0]]])
    fixed = KBRLValues(L.greedy_kbrl_.store, 0.95, 0.2 * 0.5, 0.5, unknown='ignore',
                       tol=1e-9, max_iter=20000).q_values(X, np.nan)
    known = ~np.isnan(fixed)
    assert known[:4].any() and not known[4].any()
    greedy = L.q_values_batch(X, explore=False)
    np.testing.assert_allclose(greedy[known], fixed[known], atol=5e-3)
    np.testing.assert_allclose(greedy[~known], plain.q_values_batch(X)[~known], atol=1e-9)
    np.testing.assert_allclose(L.q_values_batch(X), plain.q_values_batch(X), atol=1e-9)
    np.testing.assert_allclose(L.q_values(X[0], explore=False), greedy[0])
    save_model(tmp_path / 'g.npz', L)
    loaded, _ = load_model(tmp_path / 'g.npz')
    np.testing.assert_allclose(loaded.q_values_batch(X, explore=False), greedy, atol=1e-6)


@pytest.mark.parametrize('cut_forget, goal_forget', [(0.95, None), (None, None),
                                                     (0.95, 0.9)])
def test_deferred_cuts_commit_the_same_statistics_as_cuts_committed_at_once(
        cut_forget, goal_forget):
    opts = {'refit_every': 0, 'forget': 0.99, 'cut_forget': cut_forget,
            'goal_forget': goal_forget}
    now = _feed_cut_episodes(defer=False, **opts)
    for read_every in (0, 7):
        later = _feed_cut_episodes(read_every=read_every, **opts)
        assert len(later.dictionary) == len(now.dictionary)
        assert later.strategy._pending == []  # every episode end committed its cuts
        _assert_same(later.strategy.stats_, now.strategy.stats_)
        for name in ('cut', 'goal'):
            if getattr(now.strategy, f'{name}_stats_', None) is not None:
                K = now.dictionary.K_
                _assert_same(later.strategy.share_statistics(name, K),
                             now.strategy.share_statistics(name, K))
    shares = now.strategy.cut_stats_ if cut_forget else None
    assert shares is None or shares.n > 10  # cuts did happen, many rows of them
    assert now.strategy.stats_.n > shares.n if shares else True


def test_a_model_saved_with_cuts_waiting_keeps_them(tmp_path):
    rng = np.random.default_rng(2)
    L = RVMTD(_kernel(), nu=0.05, gamma=0.9, targets='joint', refit_every=0, forget=0.99,
              optimistic_value=0.0, optimistic_cut=True, novelty='visits',
              novelty_cell=0.5, cut_forget=0.95)
    L.begin_episode()
    s = rng.normal(size=2)
    for _ in range(25):
        s_next = s + 0.5 * rng.normal(size=2)
        L.update(s, int(rng.integers(3)), -1.0, s_next, None, False)
        s = s_next
    assert L.strategy._pending  # cuts wait for the episode's end
    save_model(tmp_path / 'm.npz', L)
    back, _ = load_model(tmp_path / 'm.npz')
    assert L.strategy.stats_.n > 0
    _assert_same(back.strategy.stats_, L.strategy.stats_)
