import numpy as np
import pytest
from rvmtd_core.control import run_episode
from rvmtd_core.kernels import GaussianKernel, StateActionKernel, TableActionKernel
from rvmtd_core.persistence import load_model, save_model
from rvmtd_core.rvmtd import RVMTD, JointTargets, LambdaTargets, PaperTargets


class ChainEnv:
    """States 0..n-1 on a line; the one action moves right; -1 per step; episode ends at n.

    V(i) = -(1 - gamma^(n - i)) / (1 - gamma).
    """

    def __init__(self, n=12, seed=0):
        self.n = n
        self.rng = np.random.default_rng(seed)
        self.i = 0

    def reset(self, seed=None):
        self.i = int(self.rng.integers(0, self.n))
        return np.array([float(self.i)]), {}

    def step(self, a):
        self.i += 1
        return np.array([float(self.i)]), -1.0, self.i >= self.n, False, {}


def _chain_kernel():
    return StateActionKernel(GaussianKernel([0.1]), TableActionKernel([[1.0]]))


def _closed_form(n, gamma):
    i = np.arange(n)
    return -(1 - gamma ** (n - i)) / (1 - gamma)


def test_paper_targets_equal_the_observed_discounted_returns_of_a_terminal_episode():
    gamma = 0.9
    rng = np.random.default_rng(0)
    L = RVMTD(_chain_kernel(), nu=0.5, gamma=gamma, targets='paper')
    # Hand-made episode: states revisit, so only some pairs enter the dictionary.
    S = np.array([0.0, 0.1, 3.0, 3.05, 6.0, 6.0, 9.0, 9.1])
    R = rng.normal(size=S.size)
    L.begin_episode()
    for t in range(S.size):
        term = t == S.size - 1
        L.update([S[t]], 0, R[t], [S[min(t + 1, S.size - 1)]], None if term else 0, term)
    entered_at = [0, 2, 4, 6]  # the first visit of each far-apart state
    assert len(L.dictionary) == 4
    L.end_episode()
    returns = [sum(gamma ** j * R[t + j] for j in range(S.size - t)) for t in entered_at]
    assert np.allclose(L.strategy.y_, returns, atol=1e-12)


def test_default_targets_are_monte_carlo_returns_when_lambda_is_one():
    gamma = 0.95
    L = RVMTD(_chain_kernel(), nu=1e-3, gamma=gamma, lam=1.0, forget=1.0, refit_every=0)
    R = np.array([-1.0, 2.0, 0.5, -3.0])
    L.begin_episode()
    for t in range(4):
        L.update([float(t)], 0, R[t], [float(t + 1)], None if t == 3 else 0, t == 3)
    L.end_episode()
    G = np.array([sum(gamma ** j * R[t + j] for j in range(4 - t)) for t in range(4)])
    # every pair is its own dictionary entry, so C = I and d = G
    assert np.allclose(L.strategy.stats_.C, np.eye(4))
    assert np.allclose(L.strategy.stats_.d, G)
    assert L.strategy.stats_.yy == pytest.approx(G @ G)


@pytest.mark.parametrize('targets', ['lambda', 'paper', 'joint'])
def test_chain_mdp_value_is_recovered(targets):
    n, gamma = 12, 0.9
    L = RVMTD(_chain_kernel(), nu=1e-3, gamma=gamma, lam=0.9, forget=1.0, targets=targets)
    env = ChainEnv(n)
    rng = np.random.default_rng(0)
    for _ in range(40):
        run_episode(env, L, rng, 0.0)
    V = np.array([L.q_values([float(i)], explore=False)[0] for i in range(n)])
    truth = _closed_form(n, gamma)
    assert np.max(np.abs(V - truth)) < 0.05 * np.ptp(truth)
    assert L.relevance_vectors <= len(L.dictionary)


def test_cut_off_episode_is_bootstrapped_not_minimum_norm():
    # A cut-off episode of -1 rewards must never yield positive values.
    L = RVMTD(_chain_kernel(), nu=1e-3, gamma=0.99, targets='paper')
    L.begin_episode()
    for t in range(5):
        L.update([float(t)], 0, -1.0, [float(t + 1)], 0 if t < 4 else None, False)
    L.end_episode()
    assert np.all(L.strategy.y_ < 0)
    assert np.allclose(L.strategy.y_, [-(1 - 0.99 ** (5 - t)) / 0.01 for t in range(5)])


def test_optimism_values_unrepresented_pairs_at_the_bound():
    L = RVMTD(_chain_kernel(), nu=1e-3, optimistic_value=0.0, refit_every=0)
    L.begin_episode()
    for t in range(3):
        L.update([float(t)], 0, -1.0, [float(t + 1)], 0, False)
    L.end_episode()
    assert L.q_values([1.0])[0] < -0.5  # visited: learned, negative
    assert L.q_values([50.0])[0] == 0.0  # never seen: the optimistic bound
    assert L.q_values([50.0], explore=False)[0] == pytest.approx(0.0, abs=1e-6)


def test_incremental_sufficient_statistics_equal_their_definition():
    from rvmtd_core.envs import MountainCarEnv
    from rvmtd_core.kernels import discrete_action_kernel

    k = StateActionKernel(GaussianKernel([5e-2, 5e-4]), discrete_action_kernel(3))
    L = RVMTD(k, nu=1e-3, optimistic_value=0.0, refit_every=30)
    env = MountainCarEnv(max_steps=150)
    rng = np.random.default_rng(0)
    for _ in range(3):
        run_episode(env, L, rng, 0.2)
    K = L.dictionary.K_
    assert len(L.dictionary) > 30
    # G = Phi^T Phi with phi_t = K c_t, i.e. K C K; b = K d
    st = L.strategy.stats_
    assert np.allclose(st.G, K @ st.C @ K, rtol=1e-8, atol=1e-8 * np.abs(st.G).max())
    assert np.allclose(st.b, K @ st.d, rtol=1e-8, atol=1e-8 * np.abs(st.b).max())


def test_prior_mean_fits_the_centred_targets_and_values_uncovered_regions_at_the_mean():
    from rvmtd_core.sparse_bayes import FastRVM

    gamma = 0.95
    L = RVMTD(_chain_kernel(), nu=1e-3, gamma=gamma, lam=1.0, forget=1.0, refit_every=0,
              prior_mean='mean')
    R = np.array([-1.0, -2.0, -0.5, -3.0, -1.0])
    L.begin_episode()
    for t in range(5):
        L.update([float(t)], 0, R[t], [float(t + 1)], None if t == 4 else 0, t == 4)
    L.end_episode()
    G = np.array([sum(gamma ** j * R[t + j] for j in range(5 - t)) for t in range(5)])
    # each pair its own entry: c_t = unit vectors
    assert np.allclose(L.strategy.stats_.e, np.ones(5))
    assert L.offset_ == pytest.approx(G.mean())
    # the same fit from the design matrix itself, on the centred targets
    ref = FastRVM(max_iter=L.rvm_max_iter).fit(L.dictionary.K_, G - G.mean())
    S = np.arange(5.0).reshape(-1, 1)
    want = G.mean() + ref.predict(L.dictionary.K_)
    assert np.allclose(L.predict(S, np.zeros(5, dtype=int)), want, atol=1e-6)
    # far from every relevance vector: the mean return, not 0
    assert L.q_values([50.0], explore=False)[0] == pytest.approx(G.mean())


def test_prior_mean_survives_save_and_load(tmp_path):
    from rvmtd_core.persistence import load_model, save_model

    L = RVMTD(_chain_kernel(), nu=1e-3, gamma=0.9, prior_mean='mean', refit_every=0)
    rng = np.random.default_rng(0)
    for _ in range(5):
        run_episode(ChainEnv(8), L, rng, 0.0)
    save_model(tmp_path / 'm.npz', L)
    L2, _ = load_model(tmp_path / 'm.npz')
    assert L2.config.prior_mean == 'mean' and L2.offset_ == L.offset_ != 0.0
    S = np.linspace(0, 10, 7).reshape(-1, 1)
    assert np.array_equal(L2.q_values_batch(S), L.q_values_batch(S))


def test_prior_mean_is_checked():
    with pytest.raises(ValueError, match='prior_mean'):
        RVMTD(_chain_kernel(), nu=1e-3, prior_mean='median')
    with pytest.raises(ValueError, match='prior_mean'):
        RVMTD(_chain_kernel(), nu=1e-3, targets='paper', prior_mean='mean')


@pytest.mark.parametrize('targets', ['lambda', 'paper'])
def test_bootstrapped_values_are_capped_at_the_optimistic_bound(targets):
    """A model that overshoots the bound (here: planted positive weights) must not pass the
    overshoot into the targets: -1 rewards bootstrapped from it stay negative."""
    L = RVMTD(_chain_kernel(), nu=1e-3, gamma=0.9, targets=targets, optimistic_value=0.0,
              lam=0.0, forget=1.0, refit_every=0)
    L.rv_states_ = np.array([[float(t)] for t in range(6)])
    L.rv_actions_ = np.zeros(6, dtype=int)
    L.rv_weights_ = np.full(6, 50.0)
    L.offset_ = 0.0
    assert L.q_values([3.0], explore=False)[0] > 40  # the planted overshoot
    L.begin_episode()
    for t in range(4):  # cut off: the last step bootstraps too
        L.update([float(t)], 0, -1.0, [float(t + 1)], 0, False)
    L.end_episode()
    if targets == 'lambda':
        # lambda 0: targets -1 + 0.9 min(Q(s'), 0) = -1 exactly
        assert np.allclose(L.strategy.stats_.d, -1.0)
    else:
        assert np.all(L.strategy.y_[np.isfinite(L.strategy.y_)] < 0)


def test_the_bootstrap_maximises_over_the_allowed_actions_only():
    """A masked action's value must not enter the targets: with Q(s', 1) planted high and
    action 1 masked at s', the target is r + gamma Q(s', 0)."""
    from rvmtd_core.kernels import GaussianKernel, StateActionKernel, discrete_action_kernel

    kernel = StateActionKernel(GaussianKernel((1.0,)), discrete_action_kernel(2))

    def planted():
        L = RVMTD(kernel, nu=1e-3, gamma=0.9, lam=0.0, forget=1.0, refit_every=0)
        L.rv_states_ = np.array([[5.0], [5.0]])
        L.rv_actions_ = np.array([0, 1])
        L.rv_weights_ = np.array([-10.0, -2.0])
        L.offset_ = 0.0
        return L

    q = planted().q_values([5.0], explore=False)
    assert q[1] > q[0]
    for mask, boot in ((None, q.max()), (np.array([1, 0], dtype=np.int8), q[0])):
        L = planted()
        L.begin_episode()
        L.update([0.0], 0, -1.0, [5.0], 0, False, allowed_next=mask)
        assert L.strategy.lambda_returns(L, L._episode) == pytest.approx([-1.0 + 0.9 * boot])


def _joint_episode(L, R, terminal):
    L.begin_episode()
    T = len(R)
    for t in range(T):
        last = t == T - 1
        L.update([float(t)], 0, R[t], [float(t + 1)], None if last and terminal else 0,
                 last and terminal)


def test_joint_targets_of_a_terminal_episode_are_its_observed_discounted_returns():
    gamma = 0.95
    L = RVMTD(_chain_kernel(), nu=1e-3, gamma=gamma, targets='joint', forget=1.0)
    R = np.array([-1.0, 2.0, 0.5, -3.0])
    _joint_episode(L, R, terminal=True)
    L.end_episode()
    G = np.array([sum(gamma ** j * R[t + j] for j in range(4 - t)) for t in range(4)])
    # every pair is its own dictionary entry (ALD coefficients e_t): C = I, d = G
    assert np.allclose(L.strategy.stats_.C, np.eye(4))
    assert np.allclose(L.strategy.stats_.d, G)
    assert L.strategy.stats_.n == 4


def test_joint_rows_of_a_cut_off_episode_are_anchored_at_its_last_pair():
    gamma = 0.9
    L = RVMTD(_chain_kernel(), nu=1e-3, gamma=gamma, targets='joint', forget=1.0)
    R = np.array([-1.0, -2.0, 4.0, -1.0])
    _joint_episode(L, R, terminal=False)
    L.end_episode()
    # rows e_t - gamma^(3-t) e_3 with targets sum_{j<3-t} gamma^j r_{t+j}, t = 0, 1, 2
    A = np.zeros((3, 4))
    y = np.zeros(3)
    for t in range(3):
        A[t, t] = 1.0
        A[t, 3] = -gamma ** (3 - t)
        y[t] = sum(gamma ** j * R[t + j] for j in range(3 - t))
    assert np.allclose(L.strategy.stats_.C, A.T @ A)
    assert np.allclose(L.strategy.stats_.d, A.T @ y)
    K = L.dictionary.K_
    assert np.allclose(L.strategy.stats_.G, K @ L.strategy.stats_.C @ K)
    assert np.allclose(L.strategy.stats_.b, K @ L.strategy.stats_.d)


def test_joint_refits_within_an_episode_commit_nothing_until_it_ends():
    L = RVMTD(_chain_kernel(), nu=1e-3, gamma=0.9, targets='joint', refit_every=1)
    _joint_episode(L, [-1.0, -1.0, -1.0], terminal=False)
    # fitted on the provisional rows only
    assert L.strategy.stats_.n == 0 and L.relevance_vectors > 0
    L.abort_episode()
    assert L.strategy.stats_.n == 0
    _joint_episode(L, [-1.0, -1.0, -1.0], terminal=False)
    L.end_episode()
    assert L.strategy.stats_.n == pytest.approx(2.0)  # three pairs anchored at the last: two rows


@pytest.mark.parametrize('incremental', [True, False])
def test_optimistic_cut_ends_the_rows_at_each_novel_next_state(incremental):
    gamma, bound = 0.9, 0.5
    L = RVMTD(_chain_kernel(), nu=1e-3, gamma=gamma, targets='joint', forget=1.0,
              optimistic_value=bound, optimistic_cut=True)
    L.strategy.incremental = incremental
    R = np.array([-1.0, -2.0, 4.0, -1.0])
    _joint_episode(L, R, terminal=False)  # 0 -> 1 -> 2 -> 3 -> 4, each next state new
    L.end_episode()
    # each step its own row, ending at the bound: Q(x_t) = r_t + gamma * bound
    assert np.allclose(L.strategy.stats_.C, np.eye(4))
    assert np.allclose(L.strategy.stats_.d, R + gamma * bound)
    assert L.strategy.stats_.n == 4
    C1, d1 = L.strategy.stats_.C.copy(), L.strategy.stats_.d.copy()
    # the same states again, ending at 3 (known): no cut, rows anchored at the last pair
    L.begin_episode()
    R2 = [-1.0, -1.0, -3.0]
    for t in range(3):
        L.update([float(t)], 0, R2[t], [float(t + 1)], 0, False)
    assert L.strategy.stats_.n == 4  # nothing committed within the episode
    L.end_episode()
    A = np.array([[1.0, 0.0, -gamma ** 2, 0.0], [0.0, 1.0, -gamma, 0.0]])
    y = np.array([R2[0] + gamma * R2[1], R2[1]])
    C = L.strategy.stats_.C
    assert np.allclose(C[:4, :4] - C1, A.T @ A)
    assert np.allclose(L.strategy.stats_.d[:4] - d1, A.T @ y)


@pytest.mark.parametrize('cut_refit', [False, True])
def test_a_cut_refits_at_once_only_with_cut_refit(cut_refit):
    # every next state new, so every step cuts; refit_every=3 within a 7-step episode
    L = RVMTD(_chain_kernel(), nu=1e-3, gamma=0.9, targets='joint', optimistic_value=0.0,
              optimistic_cut=True, refit_every=3, cut_refit=cut_refit)
    fits = []
    fit_gram = L.rvm.fit_gram
    L.rvm.fit_gram = lambda *a, **k: (fits.append(len(L.dictionary)), fit_gram(*a, **k))[1]
    L.begin_episode()
    for t in range(7):
        L.update([float(t)], 0, -1.0, [float(t + 1)], 0, False)
    within = len(fits)
    L.end_episode()
    # the schedule counts steps since the last refit, whatever the cuts: steps 3 and 6
    assert within == (7 if cut_refit else 2)
    # the episode's end fits what the cut after the last refit committed
    assert len(fits) == within + (0 if cut_refit else 1)


def test_soft_novelty_draws_each_pair_to_the_bound_by_its_gp_variance():
    bound = -0.5
    L = RVMTD(_chain_kernel(), nu=1e-3, gamma=0.9, targets='joint', forget=1.0,
              optimistic_value=bound, novelty='soft')
    assert np.allclose(L.q_values_batch(np.array([[0.0]])), bound)  # nothing known yet
    _joint_episode(L, [-1.0, -2.0, -1.0, -3.0], terminal=True)
    L.end_episode()
    D = L.dictionary
    K = D.features(D.states_, D.actions_)
    for x in (0.0, 2.5, 1.7, 9.0):
        k = D.features(np.array([[x]]), np.array([0]))[0]
        delta = 1.0 - k @ np.linalg.solve(K, k)  # the GP's variance of Q(x) given D, prior 1
        mean = L.q_values_batch(np.array([[x]]), explore=False)[0, 0]
        q = L.q_values_batch(np.array([[x]]))[0, 0]
        assert q == pytest.approx(mean + delta * (bound - mean), abs=1e-9)
    assert 0.05 < 1.0 - (lambda k: k @ np.linalg.solve(K, k))(
        D.features(np.array([[2.5]]), np.array([0]))[0]) < 0.95  # a pair in between
    with pytest.raises(ValueError, match="novelty='soft' needs an optimistic_value"):
        RVMTD(_chain_kernel(), targets='joint', novelty='soft')


@pytest.mark.parametrize('cut_novelty', [None, 'ald', 'visits'])
def test_the_cuts_novelty_test_can_differ_from_the_values(cut_novelty):
    # 0.15 is in another novelty cell than 0 (side 0.35 sd = 0.11) but the ALD test
    # (residual 0.2 < nu = 0.3) calls it known
    L = RVMTD(_chain_kernel(), nu=0.3, gamma=0.9, targets='joint', forget=1.0,
              optimistic_value=0.0, optimistic_cut=True, novelty='soft',
              cut_novelty=cut_novelty)
    L.begin_episode()
    L.update([0.0], 0, -1.0, [0.15], 0, False)
    cut = getattr(L.strategy, 'stats_', None) is not None and L.strategy.stats_.n == 1
    assert cut == (cut_novelty == 'visits')
    with pytest.raises(ValueError, match='cut_novelty needs optimistic_cut'):
        RVMTD(_chain_kernel(), targets='joint', optimistic_value=0.0, cut_novelty='ald')


def test_the_optimism_stops_after_explore_goals_terminal_episodes(tmp_path):
    bound = 0.0
    L = RVMTD(_chain_kernel(), nu=1e-3, gamma=0.9, targets='joint', forget=1.0,
              optimistic_value=bound, optimistic_cut=True, explore_goals=2)
    probe = np.array([[2.5]])  # never in the dictionary, near enough for a value
    assert L.exploring and L.q_values_batch(probe)[0, 0] == bound
    _joint_episode(L, [-1.0, -1.0, -1.0], terminal=False)  # cut at each new next state
    L.end_episode()
    assert L.strategy.stats_.n == 3 and L.goals_ == 0
    for goals in (1, 2):
        assert L.exploring and L.q_values_batch(probe)[0, 0] == bound
        _joint_episode(L, [-1.0, -1.0, -1.0], terminal=True)
        L.end_episode()
        assert L.goals_ == goals
    assert not L.exploring
    mean = L.q_values_batch(probe, explore=False)[0, 0]
    assert L.q_values_batch(probe)[0, 0] == mean < bound - 1e-3
    # no cut any more: the new next states 4..6 end nothing, the rows anchor at the last pair
    n = L.strategy.stats_.n
    L.begin_episode()
    for t in range(6):
        L.update([float(t)], 0, -1.0, [float(t + 1)], 0, False)
    L.end_episode()
    assert L.strategy.stats_.n == n + 5
    path = tmp_path / 'm.npz'
    save_model(path, L)
    loaded = load_model(path)[0]
    assert loaded.goals_ == 2 and not loaded.exploring


@pytest.mark.parametrize('terminal', [True, False])
def test_td_rows_are_added_beside_the_joint_rows(terminal):
    gamma, w = 0.9, 2.0
    R = np.array([-1.0, -2.0, 4.0])
    rows = {}
    for weight in (0.0, w):
        L = RVMTD(_chain_kernel(), nu=1e-3, gamma=gamma, targets='joint', forget=1.0,
                  td_weight=weight, refit_every=1)
        _joint_episode(L, R, terminal=terminal)
        L.end_episode()
        rows[weight] = L.strategy.stats_
    # one TD row per step but the last: e_t - gamma e_{t+1}, target r_t; the terminal
    # step's own row e_L with r_L
    A = [np.eye(3)[t] - gamma * np.eye(3)[t + 1] for t in range(2)]
    y = list(R[:2])
    if terminal:
        A.append(np.eye(3)[2])
        y.append(R[2])
    A, y = np.array(A), np.array(y)
    assert np.allclose(rows[w].C - rows[0.0].C, w * A.T @ A)
    assert np.allclose(rows[w].d - rows[0.0].d, w * A.T @ y)
    assert rows[w].n - rows[0.0].n == pytest.approx(w * len(y))
    K = L.dictionary.K_
    assert np.allclose(rows[w].G, K @ rows[w].C @ K)


def test_optimistic_cut_needs_a_bound_and_acts_on_joint_targets_only():
    with pytest.raises(ValueError, match='optimistic_cut needs an optimistic_value'):
        RVMTD(_chain_kernel(), nu=0.1, targets='joint', optimistic_cut=True)
    # like the other options a target kind does not use, kept without effect, so that one
    # preset serves rvmtd and rvmtd-paper
    paper = RVMTD(_chain_kernel(), nu=0.1, targets='paper', optimistic_value=0.0,
                  optimistic_cut=True, td_weight=1.0)
    assert isinstance(paper.strategy, PaperTargets)


def test_joint_targets_are_checked_and_saved(tmp_path):
    from rvmtd_core.persistence import load_model, save_model

    with pytest.raises(ValueError, match='targets'):
        RVMTD(_chain_kernel(), nu=0.1, targets='td')
    with pytest.raises(ValueError, match="prior_mean='mean' needs targets='lambda'"):
        RVMTD(_chain_kernel(), nu=0.1, targets='joint', prior_mean='mean')
    L = RVMTD(_chain_kernel(), nu=1e-3, gamma=0.9, targets='joint')
    _joint_episode(L, [-1.0, -1.0, -1.0], terminal=True)
    L.end_episode()
    save_model(tmp_path / 'm.npz', L)
    L2, _ = load_model(tmp_path / 'm.npz')
    assert L2.config == L.config and L2.config.targets == 'joint'
    assert np.allclose(L2.q_values([1.0]), L.q_values([1.0]))


def test_methods_for_users_are_target_kinds_of_one_model():
    from rvmtd_core.presets import make_learner

    k = _chain_kernel()
    paper = make_learner('rvmtd-paper', k, 0.1, targets='joint', sigma=2.0)
    assert paper.method == 'rvmtd-paper' and paper.config.targets == 'paper'
    assert isinstance(paper.strategy, PaperTargets) and paper.rvm_max_iter == 1000
    joint = make_learner('rvmtd', k, 0.1, 0.9, targets='joint', lam=0.5)
    assert joint.method == 'rvmtd' and isinstance(joint.strategy, JointTargets)
    assert joint.gamma == 0.9 and joint.rvm_max_iter == 50
    assert isinstance(make_learner('rvmtd', k, 0.1).strategy, LambdaTargets)
    with pytest.raises(ValueError, match="'paper' is the method 'rvmtd-paper'"):
        make_learner('rvmtd', k, 0.1, targets='paper')
    with pytest.raises(ValueError, match='unknown learner options lamda'):
        make_learner('gptd', k, 0.1, lamda=0.5)


@pytest.mark.parametrize('targets, explored', [('lambda', -3.0), ('joint', -3.0),
                                               ('paper', 0.0)])
def test_before_any_fit_values_are_zero_or_the_optimistic_bound(targets, explored):
    L = RVMTD(_chain_kernel(), nu=1e-3, optimistic_value=-3.0, targets=targets)
    assert not L.fitted and not hasattr(L, 'rv_weights_') and L.relevance_vectors == 0
    S = np.array([[0.0], [4.0]])
    assert np.array_equal(L.q_values_batch(S), np.full((2, 1), explored))
    assert np.array_equal(L.q_values_batch(S, explore=False), np.zeros((2, 1)))
    mean, std = L.predict(S, np.zeros(2, dtype=int), return_std=True)
    assert np.array_equal(mean, np.zeros(2)) and np.array_equal(std, np.zeros(2))
    _joint_episode(L, [-1.0, -1.0], terminal=True)
    L.end_episode()
    assert L.fitted and L.q_values([0.0], explore=False)[0] < 0


def test_visit_novelty_holds_until_the_pair_is_tried_in_its_cell(tmp_path):
    from rvmtd_core.persistence import load_model, save_model

    k = StateActionKernel(GaussianKernel([1.0]), TableActionKernel(np.eye(2)))
    L = RVMTD(k, nu=0.1, gamma=0.9, targets='joint', optimistic_value=0.0, novelty='visits',
              novelty_cell=0.5)
    L.begin_episode()
    L.update([0.1], 0, -1.0, [0.3], 1, False)
    # cell [0, 0.5) has action 0 tried; action 1 there and anything in [0.5, 1) is new
    assert L.novel(np.array([[0.4], [0.6]])).tolist() == [[False, True], [True, True]]
    # the ALD test calls (0.6, 0) known: the kernel reaches that far
    ald = RVMTD(k, nu=0.3, gamma=0.9, targets='joint', optimistic_value=0.0)
    ald.begin_episode()
    ald.update([0.1], 0, -1.0, [0.3], 1, False)
    assert not ald.novel(np.array([[0.6]]))[0, 0]
    L.update([0.3], 1, -1.0, [0.7], 0, False)
    L.end_episode()
    assert L.novel(np.array([[0.2]])).tolist() == [[False, False]]
    assert L.q_values([0.6]).tolist() == [0.0, 0.0]  # novel: the bound
    save_model(tmp_path / 'm.npz', L)
    L2, _ = load_model(tmp_path / 'm.npz')
    assert L2.visited_ == L.visited_ == {((0,), 0), ((0,), 1)}


def test_shared_visit_novelty_tries_the_similar_actions_of_the_cell_at_once():
    from rvmtd_core.kernels import compass_action_kernel

    k = StateActionKernel(GaussianKernel([1.0, 1.0]), compass_action_kernel())
    opts = dict(nu=0.1, gamma=0.9, targets='joint', optimistic_value=0.0, novelty='visits',
                novelty_cell=0.5)
    own = RVMTD(k, **opts)
    shared = RVMTD(k, novelty_share=0.6, **opts)
    for L in (own, shared):
        L.begin_episode()
        L.update([0.1, 0.1], 2, -1.0, [0.1, 0.3], 2, False)
    here, there = np.array([[0.2, 0.2]]), np.array([[0.7, 0.2]])
    assert np.flatnonzero(~own.novel(here)[0]).tolist() == [2]
    # the compass kernel's 0.6: the headings 45 degrees either side of the tried one
    assert np.flatnonzero(~shared.novel(here)[0]).tolist() == [1, 2, 3]
    assert shared.novel(there).all()  # another cell: nothing tried
    assert shared.q_values(here[0])[[0, 4, 5, 6, 7]].tolist() == [0.0] * 5


def _afterstate_walk(L, steps, seed=0):
    """A random walk of compass steps of 0.5 m, rewards -1, one episode."""
    rng = np.random.default_rng(seed)
    s = np.zeros(2)
    L.begin_episode()
    a = int(rng.integers(8))
    for _ in range(steps):
        s2 = s + 0.5 * np.array([np.cos(a * np.pi / 4), np.sin(a * np.pi / 4)])
        a2 = int(rng.integers(8))
        L.update(s, a, -1.0, s2, a2, False)
        s, a = s2, a2
    L.end_episode()


@pytest.mark.parametrize('learner', ['rvmtd', 'gptd'])
def test_action_values_of_an_afterstate_kernel_are_its_predictions(learner):
    from rvmtd_core.gptd import GPTD
    from rvmtd_core.kernels import compass_action_kernel, compass_shifts
    kernel = StateActionKernel(GaussianKernel([1.0, 1.0]), compass_action_kernel(),
                               compass_shifts(0.5))
    L = (RVMTD(kernel, nu=0.1, targets='joint', optimistic_value=0.0) if learner == 'rvmtd'
         else GPTD(kernel, nu=0.1))
    _afterstate_walk(L, 40)
    S = np.random.default_rng(3).normal(size=(6, 2))
    Q = L.q_values_batch(S, explore=False)
    for a in range(8):
        np.testing.assert_allclose(Q[:, a], L.predict(S, np.full(6, a)), atol=1e-9)
    if learner == 'rvmtd':
        D = L.dictionary
        K = D.features(D.states_, D.actions_)
        for a in range(8):
            k = D.features(S, np.full(6, a))
            delta = 1.0 - np.einsum('ij,ij->i', k, np.linalg.solve(K, k.T).T)
            np.testing.assert_allclose(L.residuals(S)[:, a], np.clip(delta, 0, 1), atol=1e-8)


def test_a_whitened_rvm_learner_predicts_what_it_saves(tmp_path):
    kernel = StateActionKernel(GaussianKernel([1.0, 1.0]), TableActionKernel(np.eye(8)))
    L = RVMTD(kernel, nu=0.1, targets='joint', rvm_basis='whitened')
    _afterstate_walk(L, 60, seed=4)
    assert L.relevance_vectors == len(L.dictionary)  # dense over the dictionary
    assert 0 < L.rvm.kept_ <= len(L.dictionary)
    S = np.random.default_rng(5).normal(size=(4, 2))
    Q = L.q_values_batch(S, explore=False)
    for a in range(8):
        np.testing.assert_allclose(Q[:, a], L.predict(S, np.full(4, a)), atol=1e-9)
    save_model(tmp_path / 'm.npz', L)
    M, _ = load_model(tmp_path / 'm.npz')
    np.testing.assert_allclose(M.q_values_batch(S, explore=False), Q, atol=1e-9)
    with pytest.raises(ValueError, match="rvm_basis='whitened' needs targets='joint'"):
        RVMTD(kernel, targets='lambda', rvm_basis='whitened')


def _two_action_kernel():
    return StateActionKernel(GaussianKernel([1.0]), TableActionKernel([[1.0, 0.3], [0.3, 1.0]]))


def _random_episodes(L, n, seed):
    """``n`` short episodes on a line, two actions, rewards -1 (-3 for action 1), and the
    latest fit's greedy values of ``probe`` after each episode's end."""
    rng = np.random.default_rng(seed)
    probe = np.linspace(0.0, 6.0, 7)[:, None]
    after = []
    for _ in range(n):
        L.begin_episode()
        x = float(rng.uniform(0, 2))
        a = int(rng.integers(2))
        for t in range(6):
            nx, na = x + rng.uniform(0.5, 1.0), int(rng.integers(2))
            last = t == 5
            L.update([x], a, -1.0 - 2.0 * a, [nx], None if last else na, last)
            x, a = nx, na
        L.end_episode()
        after.append(L.latest_values(probe))
    return probe, after


def _fits_equal(plain, variant, n, seed):
    """Train ``plain`` and ``variant`` on the same ``n`` random episodes, assert the latest
    fit after each is the same, and return the probe states."""
    probe, after_plain = _random_episodes(plain, n, seed)
    _, after_variant = _random_episodes(variant, n, seed)
    for a, b in zip(after_plain, after_variant):
        np.testing.assert_allclose(a, b, atol=1e-9)
    return probe, after_plain, after_variant


def test_greedy_models_average_the_models_of_the_last_episode_ends(tmp_path):
    opts = dict(nu=0.05, gamma=0.9, targets='joint', forget=0.99, optimistic_value=0.0)
    one = RVMTD(_two_action_kernel(), **opts)
    three = RVMTD(_two_action_kernel(), greedy_models=3, **opts)
    # training acts on the latest fit whatever greedy_models is
    probe, after_one, after_three = _fits_equal(one, three, 5, seed=4)
    np.testing.assert_allclose(one.q_values_batch(probe), three.q_values_batch(probe),
                               atol=1e-9)
    np.testing.assert_allclose(one.q_values_batch(probe, explore=False), after_one[-1],
                               atol=1e-9)
    mean3 = np.mean(after_three[-3:], axis=0)
    got = three.q_values_batch(probe, explore=False)
    np.testing.assert_allclose(got, mean3, atol=1e-9)
    assert np.abs(got - after_three[-1]).max() > 1e-3  # the models differ: not the latest
    path = tmp_path / 'm.npz'
    save_model(path, three)
    loaded = load_model(path)[0]
    np.testing.assert_allclose(loaded.q_values_batch(probe, explore=False), mean3, atol=1e-9)
    assert len(loaded.greedy_snapshots_) == 3


def test_greedy_models_are_the_latest_fit_before_the_first_episode_end_and_refused_below_one():
    L = RVMTD(_two_action_kernel(), nu=0.05, gamma=0.9, targets='joint', greedy_models=4)
    L.begin_episode()
    for t in range(4):
        L.update([float(t)], 0, -1.0, [float(t + 1)], 0, False)
    probe = np.array([[1.0], [2.5]])
    assert L.greedy_model() is None
    np.testing.assert_allclose(L.q_values_batch(probe, explore=False), L.latest_values(probe))
    with pytest.raises(ValueError, match='greedy_models'):
        RVMTD(_two_action_kernel(), targets='joint', greedy_models=0)


def test_a_model_file_with_inconsistent_greedy_snapshots_is_refused(tmp_path):
    L = RVMTD(_two_action_kernel(), nu=0.05, gamma=0.9, targets='joint', greedy_models=2)
    _random_episodes(L, 2, seed=1)
    arrays = L.get_arrays()
    arrays['greedy_counts'] = arrays['greedy_counts'] + 1
    fresh = RVMTD(_two_action_kernel(), nu=0.05, gamma=0.9, targets='joint', greedy_models=2)
    with pytest.raises(ValueError, match='greedy-model snapshots of inconsistent shapes'):
        fresh.set_arrays(arrays)


def test_a_posterior_sample_per_episode_drives_training_and_has_the_posterior_moments(tmp_path):
    opts = dict(nu=0.05, gamma=0.9, targets='joint', forget=0.99, optimistic_value=0.0)
    mean = RVMTD(_two_action_kernel(), **opts)
    sampled = RVMTD(_two_action_kernel(), posterior_sample=2.0, **opts)
    # the sample changes what the robot acts on, never the fit
    probe, _, _ = _fits_equal(mean, sampled, 6, seed=3)
    latest = sampled.latest_values(probe)
    novel = sampled.novel(probe)
    assert not novel.all()
    draws = []
    for _ in range(600):
        sampled.begin_episode()
        q = sampled.q_values_batch(probe)
        np.testing.assert_array_equal(q, sampled.q_values_batch(probe))  # fixed per episode
        np.testing.assert_array_equal(q[novel], 0.0)  # the untried pairs stay at the bound
        np.testing.assert_allclose(sampled.q_values_batch(probe, explore=False), latest)
        draws.append(q)
    draws = np.array(draws)[:, ~novel]
    assert draws.std(axis=0).max() > 0.05  # the samples move
    # their moments are the posterior's: mean phi^T mu, variance scale^2 phi^T Sigma phi
    S = np.repeat(probe, 2, axis=0)[~novel.reshape(-1)]
    A = np.tile([0, 1], probe.shape[0])[~novel.reshape(-1)]
    F = sampled.kernel(S, A, sampled.rv_states_, sampled.rv_actions_)
    sd = 2.0 * np.sqrt(np.einsum('ij,jk,ik->i', F, sampled.rvm.Sigma_, F))
    np.testing.assert_allclose(draws.mean(axis=0), latest[~novel], atol=4 * sd.max() / 24)
    np.testing.assert_allclose(draws.std(axis=0), sd, rtol=0.15, atol=1e-6)
    # no sample rises above the bound: with a bound inside the samples' range they stop at it
    low = RVMTD(_two_action_kernel(), posterior_sample=2.0, **{**opts, 'optimistic_value': -3.0})
    _random_episodes(low, 6, seed=3)
    capped = []
    for _ in range(50):
        low.begin_episode()
        capped.append(low.q_values_batch(probe)[~novel])
    capped = np.array(capped)
    assert capped.max() <= -3.0 and (capped == -3.0).mean() > 0.05
    assert (capped < -3.0).any()
    # a resumed run draws as an uninterrupted one
    path = tmp_path / 'm.npz'
    save_model(path, sampled)
    resumed = load_model(path)[0]
    sampled.begin_episode()
    resumed.begin_episode()
    np.testing.assert_allclose(resumed.q_values_batch(probe), sampled.q_values_batch(probe),
                               atol=1e-9)


def test_a_posterior_sample_needs_a_non_negative_scale_and_the_kernel_basis():
    with pytest.raises(ValueError, match='posterior_sample'):
        RVMTD(_two_action_kernel(), targets='joint', posterior_sample=-1.0)
    with pytest.raises(ValueError, match="posterior_sample needs rvm_basis='kernel'"):
        RVMTD(_two_action_kernel(), targets='joint', posterior_sample=1.0,
              rvm_basis='whitened')
