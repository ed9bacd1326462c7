"""Kernel-based RL over stored transitions: the fixed point against closed forms."""

import numpy as np
import pytest
from rvmtd_core.kbrl import KBRLValues, TransitionStore, kernel_matrix

GAMMA = 0.9


def chain(n=4, stay_reward=-5.0):
    """States 0 .. n on a line, 1 m apart. Action 0 moves right (-1), the step into n ends
    the episode; action 1 stays put (``stay_reward``)."""
    st = TransitionStore(1, 2)
    for i in range(n):
        st.add([i], 0, -1.0, [i + 1], i == n - 1)
        st.add([i], 1, stay_reward, [i], False)
    return st


def test_chain_fixed_point_is_the_discounted_step_count():
    # variance 0.01: neighbours 1 m apart are 10 sigma away, beyond the truncation
    kb = KBRLValues(chain(), GAMMA, variance=0.01, min_mass=0.5, tol=1e-12)
    Q = kb.q_values(np.arange(4.0)[:, None])
    steps = 4 - np.arange(4)
    v = -(1 - GAMMA ** steps) / (1 - GAMMA)
    np.testing.assert_allclose(Q[:, 0], v, atol=1e-9)
    np.testing.assert_allclose(Q[:, 1], -5.0 + GAMMA * v, atol=1e-9)
    assert kb.residual_ <= 1e-12


def test_weights_are_normalised_averages():
    st = TransitionStore(1, 1)
    st.add([0.0], 0, -1.0, [5.0], True)
    st.add([0.1], 0, -3.0, [5.0], True)
    kb = KBRLValues(st, GAMMA, variance=0.01, min_mass=0.5)
    k = np.exp(-0.1 ** 2 / 0.02)
    assert kb.q_values([[0.0]])[0, 0] == pytest.approx((-1.0 - 3.0 * k) / (1 + k))
    assert kb.q_values([[0.05]])[0, 0] == pytest.approx(-2.0)


def test_untried_pairs_are_optimistic_until_tried():
    st = TransitionStore(1, 2)
    for i in range(3):
        st.add([i], 0, -1.0, [i + 1], i == 2)
    kb = KBRLValues(st, GAMMA, variance=0.01, min_mass=0.5, optimistic=0.0)
    # action 1 never tried: 0 everywhere, so V = 0 and action 0 is worth just its reward
    np.testing.assert_allclose(kb.q_values(np.arange(3.0)[:, None]), [[-1, 0]] * 3)
    # masking action 1 out at the next states brings the chain's values back
    st2 = TransitionStore(1, 2)
    for i in range(3):
        st2.add([i], 0, -1.0, [i + 1], i == 2, allowed_next=[True, False])
    kb2 = KBRLValues(st2, GAMMA, variance=0.01, min_mass=0.5)
    np.testing.assert_allclose(kb2.q_values([[0.0]])[0, 0], -(1 + GAMMA + GAMMA ** 2))
    # far from every stored state, both actions are unknown
    np.testing.assert_allclose(kb2.q_values([[10.0]]), [[0.0, 0.0]])


def test_fixed_point_does_not_depend_on_the_start():
    rng = np.random.default_rng(0)
    st = TransitionStore(2, 3)
    for _ in range(200):
        s = rng.uniform(0, 3, 2)
        a = int(rng.integers(3))
        s2 = np.clip(s + [[0.3, 0], [0, 0.3], [-0.3, -0.3]][a], 0, 3)
        st.add(s, a, -1.0, s2, bool(s2.sum() < 0.4))
    a = KBRLValues(st, GAMMA, variance=0.05, min_mass=0.2, tol=1e-10)
    b = KBRLValues(st, GAMMA, variance=0.05, min_mass=0.2, tol=1e-10,
                   V0=rng.uniform(-50, 0, len(st)))
    np.testing.assert_allclose(a.V_, b.V_, atol=1e-8)
    assert a.V_.max() <= 0.0 and a.V_.min() >= -1 / (1 - GAMMA) - 1e-9


def test_kernel_matrix_truncates_at_the_radius():
    K = kernel_matrix([[0.0, 0.0]], [[0.0, 0.0], [0.29, 0.0], [0.31, 0.0]], 0.01, radius=3)
    np.testing.assert_allclose(K.toarray(), [[1.0, np.exp(-0.29 ** 2 / 0.02), 0.0]])


def test_store_round_trip_and_bad_arrays():
    st = chain()
    arrays = st.to_arrays('t_')
    back = TransitionStore(1, 2)
    back.set_arrays(arrays, 't_')
    for x, y in zip(st.arrays(), back.arrays()):
        np.testing.assert_array_equal(x, y)
    back.add([9.0], 1, -1.0, [9.0], False)
    assert len(back) == len(st) + 1
    arrays['t_R'] = arrays['t_R'][:-1]
    with pytest.raises(ValueError, match='inconsistent shapes'):
        TransitionStore(1, 2).set_arrays(arrays, 't_')
    with pytest.raises(ValueError, match='action 2'):
        st.add([0.0], 2, -1.0, [0.0], False)


def test_ignoring_unknown_pairs_propagates_the_tried_ones():
    st = TransitionStore(1, 2)
    for i in range(3):
        st.add([i], 0, -1.0, [i + 1], i == 2)
    kb = KBRLValues(st, GAMMA, variance=0.01, min_mass=0.5, unknown='ignore', tol=1e-12)
    Q = kb.q_values(np.arange(3.0)[:, None])
    np.testing.assert_allclose(Q[:, 0], [-(1 + GAMMA + GAMMA ** 2), -(1 + GAMMA), -1.0])
    np.testing.assert_allclose(Q[:, 1], 0.0)  # still optimistic for acting
    with pytest.raises(ValueError, match='unknown'):
        KBRLValues(st, GAMMA, variance=0.01, min_mass=0.5, unknown='pessimistic')


class _Chain:
    """States 0 .. n - 1 on a line, one action moving right, -1 a step, ends at n."""

    def __init__(self, n=12, seed=0):
        self.n, self.rng, self.i = n, np.random.default_rng(seed), 0

    def reset(self, seed=None):
        self.i = int(self.rng.integers(0, self.n))
        return np.array([float(self.i)]), {}

    def step(self, a):
        self.i += 1
        return np.array([float(self.i)]), -1.0, self.i >= self.n, False, {}


def _kbrl_learner(**options):
    from rvmtd_core.kernels import GaussianKernel, StateActionKernel, TableActionKernel
    from rvmtd_core.rvmtd import RVMTD

    kernel = StateActionKernel(GaussianKernel([0.1]), TableActionKernel([[1.0]]))
    return RVMTD(kernel, **{'nu': 1e-3, 'gamma': GAMMA, 'targets': 'kbrl',
                            'optimistic_value': 0.0, 'kbrl_variance': 0.01, **options})


def test_rvmtd_kbrl_targets_recover_the_chain_values():
    from rvmtd_core.control import run_episode

    n = 12
    L = _kbrl_learner()
    rng, env = np.random.default_rng(0), _Chain(n)
    for _ in range(40):
        run_episode(env, L, rng, 0.0)
    # the rows' targets are the closed form itself ...
    kb = L.strategy.values_
    i = kb.S[:, 0].astype(int)
    np.testing.assert_allclose(kb.q_stored(), -(1 - GAMMA ** (n - i)) / (1 - GAMMA),
                               atol=1e-2)
    # ... and the sparse model compresses them
    V = np.array([L.q_values([float(s)], explore=False)[0] for s in range(n)])
    truth = -(1 - GAMMA ** (n - np.arange(n))) / (1 - GAMMA)
    assert np.max(np.abs(V - truth)) < 0.05 * np.ptp(truth)
    assert L.relevance_vectors <= len(L.dictionary)


def test_rvmtd_kbrl_is_saved_with_its_transitions_and_checked(tmp_path):
    from rvmtd_core.control import run_episode
    from rvmtd_core.persistence import load_model, save_model

    with pytest.raises(ValueError, match="targets='kbrl' needs optimistic_value"):
        _kbrl_learner(optimistic_value=None)
    L = _kbrl_learner()
    rng, env = np.random.default_rng(1), _Chain(seed=1)
    for _ in range(5):
        run_episode(env, L, rng, 0.0)
    save_model(tmp_path / 'm.npz', L)
    L2, _ = load_model(tmp_path / 'm.npz')
    assert L2.config == L.config
    for x, y in zip(L.strategy.store_.arrays(), L2.strategy.store_.arrays()):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_allclose(L2.q_values([3.0]), L.q_values([3.0]))
    # the loaded model learns on from every transition it had
    run_episode(_Chain(seed=2), L2, rng, 0.0)
    assert len(L2.strategy.values_.A) > len(L.strategy.values_.A)


def test_kbrl_policy_acts_on_known_values_and_falls_back_elsewhere():
    from rvmtd_core.kbrl import KBRLPolicy

    class Fallback:
        def q_values(self, s, explore=True):
            return np.array([-7.0, -8.0])

    st = TransitionStore(1, 2)
    st.add([0.0], 1, -1.0, [5.0], True)
    kb = KBRLValues(st, GAMMA, variance=0.01, min_mass=0.5)
    np.testing.assert_allclose(KBRLPolicy(kb, Fallback()).q_values([0.0]), [-7.0, -1.0])
    np.testing.assert_allclose(KBRLPolicy(kb).q_values([0.0]), [0.0, -1.0])


@pytest.mark.parametrize('unknown', ['optimistic', 'ignore'])
def test_values_of_a_few_states_are_those_of_the_sparse_path(unknown):
    rng = np.random.default_rng(8)
    store = TransitionStore(2, 3)
    for _ in range(400):
        s = rng.uniform(0, 3, size=2)
        store.add(s, int(rng.integers(3)), -1.0, s + rng.normal(scale=0.2, size=2),
                  rng.random() < 0.05, rng.random(3) < 0.8)
    kv = KBRLValues(store, 0.9, 0.05, 0.5, unknown=unknown)
    X = rng.uniform(-0.5, 3.5, size=(3 * KBRLValues.FEW, 2))  # some with no data near
    many = kv.q_values(X, np.nan)
    few = np.vstack([kv.q_values(X[i:i + 4], np.nan) for i in range(0, len(X), 4)])
    assert np.isnan(many).any() and (~np.isnan(many)).any()
    np.testing.assert_array_equal(np.isnan(few), np.isnan(many))
    np.testing.assert_allclose(few[~np.isnan(many)], many[~np.isnan(many)], rtol=1e-12)
    np.testing.assert_allclose(kv.q_values(X[:2]), np.where(np.isnan(many[:2]), 0.0, many[:2]))


def test_a_next_state_with_no_known_action_takes_the_fallback_value():
    st = TransitionStore(1, 2)
    st.add([0.0], 0, -1.0, [5.0], False)  # nothing is known at 5
    st.add([0.0], 1, -1.0, [0.0], False)
    bare = KBRLValues(st, GAMMA, 0.05, 0.5, unknown='ignore')
    fell = KBRLValues(st, GAMMA, 0.05, 0.5, unknown='ignore', fallback=[-50.0, 0.0])
    assert bare.q_values([[0.0]])[0, 0] == pytest.approx(-1.0)  # the bound, 0, at 5
    assert fell.q_values([[0.0]])[0, 0] == pytest.approx(-1.0 + GAMMA * -50.0)
    # at 0 an action is known, so it keeps its fixed point: staying (-1 a step for ever)
    # now beats the step to 5, where the bound made the step look best
    assert fell.q_values([[0.0]])[0].max() == pytest.approx(-1.0 / (1.0 - GAMMA), abs=1e-3)
    assert bare.q_values([[0.0]])[0].argmax() == 0


def test_greedy_kbrl_takes_the_model_where_nothing_is_known():
    from rvmtd_core.kbrl import GreedyKBRL

    g = GreedyKBRL(1, 2, GAMMA, 0.05, 0.5)
    g.add([0.0], 0, -1.0, [5.0], False)
    model = lambda S: np.full((len(S), 2), -50.0)  # noqa: E731
    far = np.array([[9.0]])
    np.testing.assert_allclose(g.values(far, np.full((1, 2), -7.0), model), [[-7.0, -7.0]])
    assert g.values(np.array([[0.0]]), np.zeros((1, 2)), model)[0, 0] == pytest.approx(
        -1.0 + GAMMA * -50.0)


def test_per_dimension_variances_are_the_isotropic_kernel_over_scaled_states():
    """Variances (v1, v2) over states (x, y) are variance 1 over (x / sqrt v1, y / sqrt v2):
    the same fixed point and the same values, by either of q_values' paths."""
    rng = np.random.default_rng(3)
    var = np.array([0.04, 1e-4])
    S = rng.uniform([-1, -0.05], [1, 0.05], (300, 2))
    A = rng.integers(0, 2, 300)
    S2 = S + rng.normal(0, [0.1, 0.005], (300, 2))
    R, T = -np.ones(300), rng.random(300) < 0.05
    raw, scaled = TransitionStore(2, 2), TransitionStore(2, 2)
    for j in range(300):
        raw.add(S[j], A[j], R[j], S2[j], T[j])
        scaled.add(S[j] / np.sqrt(var), A[j], R[j], S2[j] / np.sqrt(var), T[j])
    kb = KBRLValues(raw, GAMMA, var, min_mass=0.5, unknown='ignore', tol=1e-10)
    ref = KBRLValues(scaled, GAMMA, 1.0, min_mass=0.5, unknown='ignore', tol=1e-10)
    np.testing.assert_allclose(kb.V_, ref.V_, atol=1e-8)
    X = rng.uniform([-1, -0.05], [1, 0.05], (40, 2))
    for rows in (X, X[:3]):  # the sparse path and the few-state path
        np.testing.assert_allclose(kb.q_values(rows), ref.q_values(rows / np.sqrt(var)),
                                   atol=1e-8)
    np.testing.assert_allclose(kb.q_stored(), ref.q_stored(), atol=1e-8)
    # an isotropic kernel of the first variance would mix states the second keeps apart
    iso = KBRLValues(raw, GAMMA, 0.04, min_mass=0.5, unknown='ignore', tol=1e-10)
    assert np.abs(iso.V_ - ref.V_).max() > 1e-3
    with pytest.raises(ValueError, match='kernel variances must be 2 values > 0'):
        KBRLValues(raw, GAMMA, [0.04, 0.0], min_mass=0.5)
    with pytest.raises(ValueError, match='kernel variances must be 2 values > 0'):
        KBRLValues(raw, GAMMA, [0.04, 1e-4, 1.0], min_mass=0.5)


def test_relative_variance_scales_the_learners_state_kernel():
    from rvmtd_core.kbrl import relative_variance
    from rvmtd_core.kernels import GaussianKernel, StateActionKernel, discrete_action_kernel

    def kern(v):
        return StateActionKernel(GaussianKernel(v), discrete_action_kernel(3))

    assert relative_variance(kern([1.0, 1.0]), 0.075) == pytest.approx(0.075)
    assert isinstance(relative_variance(kern([2.0, 2.0]), 0.5), float)
    np.testing.assert_allclose(relative_variance(kern([5e-2, 5e-4]), 0.1), [5e-3, 5e-5])
    assert relative_variance(object(), 0.3) == pytest.approx(0.3)


@pytest.mark.parametrize('method', ['rvmtd', 'rvmtd-paper', 'gptd'])
def test_the_mountain_car_preset_deploys_kbrl_over_its_own_state_scales(method):
    """Mountain car's RVMTD greedy values are KBRL's, with a state kernel of 0.001 x the
    task's variances in each dimension (position and velocity differ 100-fold in scale),
    through the options ``rvmtd-experiment`` uses; GPTD keeps its posterior mean."""
    from rvmtd_core.presets import PRESETS, make_learner, preset_learner_opts

    preset = PRESETS['mountain-car']
    env = preset.make_env()
    learner = make_learner(method, preset.kernel(env), preset.nu,
                           **preset_learner_opts(preset, method))
    if method == 'gptd':
        assert learner.greedy_kbrl_ is None
        return
    np.testing.assert_allclose(learner.greedy_kbrl_.variance,
                               0.001 * np.asarray(preset.state_variances))
    s = np.array([-0.5, 0.0])
    learner.greedy_kbrl_.add(s, 2, -1.0, s + [0.0, 0.001], False)
    # the pushed-right pair is known at its own state and takes KBRL's value there
    q = learner.q_values(s, explore=False)
    kb = learner.greedy_kbrl_.solution().q_values(s[None], np.nan)[0]
    assert q[2] == pytest.approx(kb[2])
    assert np.isnan(kb[[0, 1]]).all()  # untried here: the learner's fit values them
