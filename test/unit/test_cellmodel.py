import numpy as np
import pytest
from rvmtd_core.cellmodel import CellRMax
from rvmtd_core.kernels import GaussianKernel, StateActionKernel, TableActionKernel
from rvmtd_core.persistence import load_model, save_model
from rvmtd_core.rvmtd import RVMTD


def _chain(model):
    """Cells 0 -> 1 -> 2 -> goal by action 1 (reward -1 each, the last terminal); action 0
    stays in its cell (reward -1); both headings allowed everywhere."""
    for c in (0, 1):
        model.add(c, 1, -1.0, c + 1, False, [1, 1])
        model.add(c, 0, -1.0, c, False, [1, 1])
    model.add(2, 1, -1.0, None, True)
    model.add(2, 0, -1.0, 2, False, [1, 1])


def test_tried_pairs_take_the_bellman_fixed_point_and_untried_ones_the_bound():
    g = 0.9
    m = CellRMax(2, g, optimistic=0.0, tol=1e-10)
    _chain(m)
    Q = m.q_values([0, 1, 2, 'never seen'])
    v2, v1 = -1.0, -1.0 - g * 1.0
    v0 = -1.0 + g * v1
    assert Q[:3, 1] == pytest.approx([v0, v1, v2])
    assert Q[:3, 0] == pytest.approx([-1 + g * v0, -1 + g * v1, -1 + g * v2])
    assert Q[3].tolist() == [0.0, 0.0]
    # a frontier two steps on (cell 2, nothing tried): its optimism reaches the start
    # through cell 1, whose one open heading is tried
    m = CellRMax(2, g, optimistic=0.0, tol=1e-10)
    m.add(0, 1, -1.0, 1, False, [0, 1])
    m.add(1, 1, -1.0, 2, False, [1, 1])
    assert m.q_values([0])[0, 1] == pytest.approx(-1.0 + g * -1.0)
    assert m.q_values([1, 2]).tolist() == [[0.0, -1.0], [0.0, 0.0]]


def test_a_heading_masked_where_the_robot_arrives_is_no_frontier_there():
    g = 0.9
    m = CellRMax(2, g, optimistic=0.0, tol=1e-10)
    m.add(0, 1, -1.0, 1, False, [0, 1])  # in cell 1 heading 0 is masked
    m.add(1, 1, -1.0, None, True)
    assert m.q_values([0])[0, 1] == pytest.approx(-1.0 + g * -1.0)
    # arriving half the time with heading 0 open: V(1) is the mean of the two cases
    m.add(0, 1, -1.0, 1, False, [1, 1])
    assert m.q_values([0])[0, 1] == pytest.approx(-1.0 + g * 0.5 * (-1.0 + 0.0))
    # where the robot stands the untried heading still reads the bound (the mask that
    # the robot acts through decides)
    assert m.q_values([1])[0, 0] == 0.0


def test_outcomes_average_by_their_counts_and_warm_solves_match_cold_ones():
    g = 0.8
    m = CellRMax(2, g, optimistic=0.0, tol=1e-12)
    m.add(0, 0, -1.0, 1, False)
    m.add(0, 0, -3.0, None, True)
    m.add(1, 0, -2.0, None, True)
    m.add(1, 1, -2.0, None, True)
    assert m.q_values([0])[0, 0] == pytest.approx(0.5 * (-1.0 + g * -2.0) + 0.5 * -3.0)
    cold = CellRMax(2, g, optimistic=0.0, tol=1e-12)
    _chain(m)
    for c, a, r, c2, t in [(0, 0, -1.0, 1, False), (0, 0, -3.0, None, True),
                           (1, 0, -2.0, None, True), (1, 1, -2.0, None, True)]:
        cold.add(c, a, r, c2, t)
    _chain(cold)
    keys = [0, 1, 2]
    assert np.allclose(m.q_values(keys), cold.q_values(keys), atol=1e-9)


def _dense_solution(transitions, n_actions, gamma, untried):
    """The values of the cell model of ``transitions`` ``(cell, a, r, next, terminal,
    mask)`` by plain value iteration over dense tables, to convergence: the oracle of
    :meth:`CellRMax.solve`."""
    cells = sorted({t[0] for t in transitions} | {t[3] for t in transitions if not t[4]})
    at = {c: i for i, c in enumerate(cells)}
    n = len(cells)
    count, reward = np.zeros((n, n_actions)), np.zeros((n, n_actions))
    P = np.zeros((n, n_actions, n))
    masks = {}
    for c, a, r, c2, term, mask in transitions:
        count[at[c], a] += 1
        reward[at[c], a] += r
        if not term:
            P[at[c], a, at[c2]] += 1
            masks.setdefault(at[c2], []).append(np.asarray(mask, bool))
    tried = count > 0
    P[tried] /= count[tried][:, None]
    mean_r = np.where(tried, reward / np.maximum(count, 1), 0.0)
    V = np.zeros(n)
    for _ in range(5000):
        Q = np.where(tried, mean_r + gamma * P @ V, untried)
        V_new = Q.max(1)
        for j, ms in masks.items():
            V_new[j] = np.mean([Q[j][m].max() for m in ms])
        if np.abs(V_new - V).max() < 1e-13:
            break
        V = V_new
    return {c: Q[at[c]] for c in cells}


def test_solves_after_each_batch_and_after_a_reload_match_dense_value_iteration():
    # many random transitions over a small grid, solved as they come (the edges' order
    # is kept between solves), then saved, reloaded and extended
    rng = np.random.default_rng(3)
    g = 0.9
    m = CellRMax(4, g, optimistic=0.0, tol=1e-12)
    seen = []
    for batch in range(6):
        for _ in range(40 if batch < 5 else 200):
            c = tuple(int(v) for v in rng.integers(0, 5, 2))
            a = int(rng.integers(4))
            term = bool(rng.random() < 0.05)
            c2 = None if term else tuple(int(v) for v in np.clip(
                np.add(c, rng.integers(-1, 2, 2)), 0, 4))
            mask = rng.random(4) < 0.7
            mask[a] = True
            r = -1.0 - float(rng.integers(3))
            m.add(c, a, r, c2, term, mask)
            seen.append((c, a, r, c2, term, mask))
        if batch == 3:  # through a model file's arrays, then on
            arrays = m.to_arrays('x_')
            m = CellRMax(4, g, optimistic=0.0, tol=1e-12)
            m.set_arrays(arrays, 'x_')
        oracle = _dense_solution(seen, 4, g, 0.0)
        keys = list(oracle)
        assert np.allclose(m.q_values(keys), [oracle[k] for k in keys], atol=1e-9)
        # the expectation sums each pair's edges in the order of their next cells, as a
        # CSR product does: every edge that does not end the episode, once, in that order
        order = m._edge_order()
        pair, nxt = m._edge_pair.view()[order], m._edge_next.view()[order]
        assert sorted(order.tolist()) == np.flatnonzero(m._edge_next.view() >= 0).tolist()
        assert np.all(np.diff(pair * 1000 + nxt) > 0)


def _cells_learner(**extra):
    k = StateActionKernel(GaussianKernel([1.0]), TableActionKernel(np.eye(2)))
    return RVMTD(k, nu=0.1, gamma=0.9, targets='joint', optimistic_value=0.0,
                 novelty='visits', novelty_cell=0.5, explore_values='cells', **extra)


def test_rvmtd_explores_on_the_cell_model_and_deploys_its_own_values(tmp_path):
    L = _cells_learner()
    L.begin_episode()
    L.update([0.1], 1, -1.0, [0.6], 1, False, allowed_next=[1, 1])
    L.update([0.6], 1, -5.0, [1.1], 0, True)
    L.end_episode()
    # training acts on R-max over cells of 0.5: [0, 0.5) -1 + 0.9 V([0.5, 1)) for action 1
    assert L.q_values([0.2]).tolist() == pytest.approx([0.0, -1.0 + 0.9 * 0.0])
    assert L.q_values([0.7])[1] == pytest.approx(-5.0)
    # the deployment does not: the RVM's posterior mean, below the bound
    assert L.q_values([0.2], explore=False)[1] != pytest.approx(L.q_values([0.2])[1])
    save_model(tmp_path / 'm.npz', L)
    L2, _ = load_model(tmp_path / 'm.npz')
    S = np.array([[0.2], [0.7], [3.0]])
    assert np.array_equal(L2.q_values_batch(S), L.q_values_batch(S))
    L2.begin_episode()
    L2.update([0.7], 0, -2.0, [0.2], 1, False)
    L2.end_episode()
    assert L2.q_values([0.7])[0] == pytest.approx(-2.0 + 0.9 * 0.0)


def test_the_cell_model_needs_a_bound_and_refuses_a_damaged_file(tmp_path):
    k = StateActionKernel(GaussianKernel([1.0]), TableActionKernel(np.eye(2)))
    with pytest.raises(ValueError, match='explore_values'):
        RVMTD(k, nu=0.1, explore_values='cells')
    with pytest.raises(ValueError, match='explore_values'):
        RVMTD(k, nu=0.1, optimistic_value=0.0, explore_values='cell')
    m = CellRMax(2, 0.9)
    _chain(m)
    arrays = m.to_arrays('x_')
    arrays['x_next'] = arrays['x_next'].copy()
    arrays['x_next'][0, 1] = 99  # a next cell that does not exist
    with pytest.raises(ValueError, match='cell model'):
        CellRMax(2, 0.9).set_arrays(arrays, 'x_')


def test_the_cell_model_takes_cells_of_its_own_size():
    L = _cells_learner(explore_cell=0.25)
    L.begin_episode()
    L.update([0.1], 1, -1.0, [0.3], 1, False, allowed_next=[1, 1])
    L.end_episode()
    # cells of 0.25: [0, 0.25) has heading 1 tried, [0.25, 0.5) nothing (the novelty's
    # cell of 0.5 counts both as one)
    assert L.q_values([0.2])[1] == pytest.approx(-1.0)
    assert L.q_values([0.3]).tolist() == [0.0, 0.0]
    assert not L.novel(np.array([[0.3]]))[0, 1]


def test_explore_untried_sets_what_an_untried_pair_is_worth_in_training():
    L = _cells_learner(explore_cell=0.25, explore_untried=-5.0)
    L.begin_episode()
    L.update([0.1], 1, -1.0, [0.3], 1, False, allowed_next=[1, 1])
    L.update([0.3], 1, -1.0, [0.6], 1, True)
    L.end_episode()
    g = 0.9
    # untried pairs and cells never entered at -5, not at the bound 0: the known way to
    # the goal (-1 - 0.9) beats the untried heading from cell 0, not the other way round
    assert L.q_values([0.1]).tolist() == pytest.approx([-5.0, -1.0 + g * -1.0])
    assert L.q_values([1.7]).tolist() == pytest.approx([-5.0, -5.0])
    assert int(np.argmax(L.q_values([0.1]))) == 1
    default = _cells_learner(explore_cell=0.25)
    default.begin_episode()
    default.update([0.1], 1, -1.0, [0.3], 1, False, allowed_next=[1, 1])
    default.update([0.3], 1, -1.0, [0.6], 1, True)
    default.end_episode()
    assert int(np.argmax(default.q_values([0.1]))) == 0
    with pytest.raises(ValueError, match='explore_untried'):
        _cells_learner(explore_untried=float('nan'))


def test_the_pessimistic_solution_values_untried_pairs_at_a_lower_bound():
    g = 0.9
    m = CellRMax(2, g, optimistic=0.0, tol=1e-10)
    m.add(0, 1, -1.0, 1, False, [1, 1])
    m.add(0, 0, -2.0, None, True)
    m.add(1, 1, -1.0, 2, False, [1, 1])  # cell 2: nothing tried, a frontier
    low = -2.0 / (1 - g)
    assert m.pessimistic() == pytest.approx(low)
    Q = m.q_values([0, 1, 2, 'never seen'], 'pessimistic', np.nan)
    assert Q[2].tolist() == pytest.approx([low, low])
    assert Q[1].tolist() == pytest.approx([low, -1.0 + g * low])
    assert Q[0].tolist() == pytest.approx([-2.0, -1.0 + g * max(low, -1.0 + g * low)])
    assert np.isnan(Q[3]).all()
    # the optimistic solution is R-max's, untouched by the pessimistic one: cell 1's
    # untried heading 0 at the bound
    assert m.q_values([0])[0].tolist() == pytest.approx([-2.0, -1.0 + g * 0.0])
    m.add(2, 0, -1.0, None, True)
    assert m.q_values([1], 'pessimistic')[0, 1] == pytest.approx(-1.0 + g * -1.0)


@pytest.mark.parametrize('explore_values', ['model', 'cells'])
def test_rvmtd_can_deploy_the_cell_models_values_of_what_was_driven(explore_values):
    k = StateActionKernel(GaussianKernel([1.0]), TableActionKernel(np.eye(2)))
    learners = [RVMTD(k, nu=0.1, gamma=0.9, targets='joint', optimistic_value=0.0,
                      novelty='visits', novelty_cell=0.5, explore_values=explore_values,
                      explore_cell=0.5, greedy_values=g) for g in ('model', 'cells')]
    for L in learners:
        L.begin_episode()
        L.update([0.1], 1, -1.0, [0.6], 1, False, allowed_next=[1, 1])
        L.update([0.6], 1, -5.0, [1.1], 0, True)
        L.end_episode()
    model, cells = learners
    low = -5.0 / (1 - 0.9)
    # a cell entered: its tried pairs' values over the transitions, the untried at the
    # lower bound
    assert cells.q_values([0.2], explore=False).tolist() == pytest.approx(
        [low, -1.0 + 0.9 * max(-5.0, low)])
    assert cells.q_values([0.7], explore=False).tolist() == pytest.approx([low, -5.0])
    # a cell never entered: the learner's own fit; training values: the same either way
    S = np.array([[3.0], [0.2]])
    assert np.array_equal(cells.q_values_batch(S[:1], explore=False),
                          model.q_values_batch(S[:1], explore=False))
    assert np.array_equal(cells.q_values_batch(S), model.q_values_batch(S))


def test_gptd_can_deploy_the_cell_models_values_and_keeps_them_in_its_file(tmp_path):
    from rvmtd_core.gptd import GPTD

    k = StateActionKernel(GaussianKernel([1.0]), TableActionKernel(np.eye(2)))
    plain, cells = GPTD(k, gamma=0.9), GPTD(k, gamma=0.9, greedy_values='cells',
                                             explore_cell=0.5)
    for L in (plain, cells):
        L.begin_episode()
        L.update([0.1], 1, -1.0, [0.6], 1, False, allowed_next=[1, 1])
        L.update([0.6], 1, -5.0, [1.1], 0, True)
        L.end_episode()
    low = -5.0 / (1 - 0.9)
    assert cells.q_values([0.7], explore=False).tolist() == pytest.approx([low, -5.0])
    S = np.array([[3.0], [0.2]])
    assert np.array_equal(cells.q_values_batch(S[:1], explore=False),
                          plain.q_values_batch(S[:1], explore=False))
    assert np.array_equal(cells.q_values_batch(S), plain.q_values_batch(S))
    save_model(tmp_path / 'g.npz', cells)
    again, _ = load_model(tmp_path / 'g.npz')
    assert np.array_equal(again.q_values_batch(S, explore=False),
                          cells.q_values_batch(S, explore=False))


def _kernel_data(model):
    """Cell 0 (side 1): heading 0 from 0.2 leads on to 1.5 in cell 1, from 0.8 to the goal;
    cell 1: heading 1 to the goal from 1.5 (reward -1) and from 1.3 (reward -5)."""
    model.add([0.2], 0, -1.0, [1.5], False, [1, 1])
    model.add([0.8], 0, -1.0, [1.9], True)
    model.add([1.5], 1, -1.0, [2.5], True)
    model.add([1.3], 1, -5.0, [2.5], True)


def test_the_kernel_refines_the_cell_values_by_the_steps_taken_from_near_the_state(tmp_path):
    from rvmtd_core.cellmodel import CellModel

    g, low = 0.9, -3.0 / (1 - 0.9)  # the lowest mean reward of a tried pair: cell 1's
    m = CellModel(2, g, [1.0], kernel=[0.1], tol=1e-12)
    _kernel_data(m)
    cells_only = CellModel(2, g, [1.0])
    _kernel_data(cells_only)
    never = lambda X: np.full((len(X), 2), -50.0)  # noqa: E731
    S = np.array([[0.2], [0.8], [0.5], [1.5], [5.0]])
    Qc = cells_only.greedy_values(S, never)
    # the cells: half of cell 0's steps end at the goal, half in cell 1 (V = mean -3)
    assert Qc[0].tolist() == pytest.approx([-1.0 + g * 0.5 * -3.0, low])
    assert Qc[3].tolist() == pytest.approx([low, -3.0])
    Q = m.greedy_values(S, never)
    # at 1.5 the kernel weighs the step from 1.5 by 1 and the one from 1.3 (two widths
    # away) by e^-2; from 0.2 the step leads to 1.5, valued so at the fixed point (one
    # step on the cells would give -1 + 0.9 * -3); from 0.8 to the goal
    e = np.exp(-2.0)
    q15 = (-1.0 - 5.0 * e) / (1.0 + e)
    assert Q[3].tolist() == pytest.approx([low, q15])
    assert Q[0].tolist() == pytest.approx([-1.0 + g * q15, low])
    assert Q[1].tolist() == pytest.approx([-1.0, low])
    # 0.3 from both of cell 0's steps (3 widths): under the mass, the cell's value
    assert Q[2].tolist() == pytest.approx(Qc[2].tolist())
    assert Q[4].tolist() == [-50.0, -50.0]
    # a model file keeps the transitions
    np.savez(tmp_path / 'm.npz', **m.to_arrays())
    again = CellModel(2, g, [1.0], kernel=[0.1], tol=1e-12)
    again.set_arrays(dict(np.load(tmp_path / 'm.npz')))
    assert np.allclose(again.greedy_values(S, never), Q)
    # a file whose transitions do not match its counts is refused, naming the model
    damaged = {k: v for k, v in np.load(tmp_path / 'm.npz').items()
               if not k.startswith(CellModel.PREFIX)}
    with pytest.raises(ValueError, match='cell model holds 4 transitions for 0'):
        CellModel(2, g, [1.0], kernel=[0.1]).set_arrays(damaged)


def test_nearest_rows_selects_each_rows_largest_weight():
    from rvmtd_core.cellmodel import nearest_rows
    from scipy import sparse

    W = sparse.csr_matrix(np.array([[0.2, 0.9, 0.0], [0.0, 0.0, 0.0], [0.5, 0.0, 0.5],
                                    [0.0, 0.1, 0.3]]))
    N = nearest_rows(W).toarray()
    # a tie goes to the lowest column; an empty row stays empty
    assert N.tolist() == [[0, 1, 0], [0, 0, 0], [1, 0, 0], [0, 0, 1]]


def test_kernel_focus_0_values_a_pair_by_the_nearest_step_not_the_kernel_average():
    from rvmtd_core.cellmodel import CellModel

    g, low = 0.9, -3.0 / (1 - 0.9)
    never = lambda X: np.full((len(X), 2), -50.0)  # noqa: E731
    m = CellModel(2, g, [1.0], kernel=[0.1], tol=1e-12, kernel_focus=0.0)
    _kernel_data(m)
    S = np.array([[0.2], [1.5], [1.35], [0.5]])
    Q = m.greedy_values(S, never)
    # at 1.5 the step from 1.5 alone (the average gave (-1 - 5 e^-2) / (1 + e^-2));
    # so from 0.2, whose step leads to 1.5, -1 + 0.9 * -1; at 1.35 the step from 1.3
    assert Q[1].tolist() == pytest.approx([low, -1.0])
    assert Q[0].tolist() == pytest.approx([-1.0 + g * -1.0, low])
    assert Q[2, 1] == pytest.approx(-5.0)
    # under the mass, the cell's value, as with the average
    cells_only = CellModel(2, g, [1.0])
    _kernel_data(cells_only)
    assert Q[3].tolist() == pytest.approx(cells_only.greedy_values(S, never)[3].tolist())


def test_kernel_focus_narrows_the_average_and_keeps_the_kernels_reach():
    from rvmtd_core.cellmodel import CellModel

    g, never = 0.9, (lambda X: np.full((len(X), 2), -50.0))
    S = np.array([[1.5], [1.35], [0.5]])
    plain = CellModel(2, g, [1.0], kernel=[0.1], tol=1e-12)
    half = CellModel(2, g, [1.0], kernel=[0.1], tol=1e-12, kernel_focus=0.5)
    for m in (plain, half):
        _kernel_data(m)
    Qp, Qh = plain.greedy_values(S, never), half.greedy_values(S, never)
    # at 1.5: the steps from 1.5 (reward -1) and 1.3 (-5, two kernel widths away) weighed
    # by a Gaussian of half the width, e^-8 against e^-2
    e = np.exp(-8.0)
    assert Qh[0, 1] == pytest.approx((-1.0 - 5.0 * e) / (1.0 + e))
    assert Qh[0, 1] > Qp[0, 1]
    # the kernel's own mass decides where the cells' values stand: the same pairs
    assert Qh[2].tolist() == pytest.approx(Qp[2].tolist())
    with pytest.raises(ValueError, match='kernel_focus'):
        CellModel(2, g, [1.0], kernel=[0.1], kernel_focus=1.5)


def test_held_greedy_values_stay_those_of_the_hold_until_the_next():
    from rvmtd_core.cellmodel import CellModel

    g, never = 0.9, (lambda X: np.full((len(X), 2), -50.0))
    S = np.array([[0.2], [1.5], [0.5], [7.5]])
    m = CellModel(2, g, [1.0], kernel=[0.1], tol=1e-12)
    _kernel_data(m)
    before = m.greedy_values(S, never)
    m.hold()
    assert np.allclose(m.greedy_values(S, never, held=True), before)
    # a cheaper way from 1.5: the live values take it, the held ones not yet
    m.add([1.5], 0, -0.5, [2.5], True)
    m.add([7.5], 1, -1.0, [8.5], True)  # a cell new since the hold: the fallback's
    live, held = m.greedy_values(S, never), m.greedy_values(S, never, held=True)
    assert live[1, 0] > held[1, 0] and np.allclose(held, before)
    assert held[3].tolist() == [-50.0, -50.0] and live[3, 1] == pytest.approx(-1.0)
    m.hold()
    assert np.allclose(m.greedy_values(S, never, held=True), live)


def test_a_hold_made_before_any_transition_reads_no_kernel_part_after_new_ones():
    from rvmtd_core.cellmodel import CellModel

    def never(X):
        return np.full((len(X), 2), -50.0)

    S = np.array([[0.2], [1.5]])
    m = CellModel(2, 0.9, [1.0], kernel=[0.1], tol=1e-12)
    m.hold()  # nothing stored yet: every value is the fallback's
    _kernel_data(m)
    assert m.greedy_values(S, never, held=True).tolist() == [[-50.0, -50.0]] * 2
    assert not np.allclose(m.greedy_values(S, never), -50.0)  # the live ones have them


def test_targets_without_optimism_act_on_their_own_values_under_exploit_values_greedy():
    k = StateActionKernel(GaussianKernel([1.0]), TableActionKernel(np.eye(2)))
    opts = dict(nu=0.1, gamma=0.9, optimistic_value=0.0, explore_values='cells',
                greedy_values='cells', explore_cell=1.0, greedy_kernel=0.1, explore_goals=1,
                exploit_values='greedy')
    paper, joint = RVMTD(k, targets='paper', **opts), RVMTD(k, targets='joint', **opts)
    assert not paper.exploring and not paper.acts_greedily  # no optimism to stop
    assert joint.exploring and not joint.acts_greedily
    joint.goals_ = paper.goals_ = 1
    assert joint.acts_greedily and not paper.acts_greedily
    paper.begin_episode()
    paper.update([0.2], 0, -1.0, [1.5], 1, False)
    paper.update([1.5], 1, -1.0, [2.5], 0, True)
    paper.end_episode()
    probe = np.array([[0.2], [1.5]])
    assert np.allclose(paper.q_values_batch(probe), paper._own_values(probe, True))


def test_exploit_values_greedy_trains_on_the_deployed_values_once_the_optimism_stops():
    k = StateActionKernel(GaussianKernel([1.0]), TableActionKernel(np.eye(2)))
    opts = dict(nu=0.1, gamma=0.9, targets='joint', optimistic_value=0.0,
                explore_values='cells', greedy_values='cells', explore_cell=1.0,
                greedy_kernel=0.1, explore_goals=1)
    probe = np.array([[0.2], [1.5]])
    learners = {v: RVMTD(k, exploit_values=v, **opts) for v in ('model', 'greedy')}
    for L in learners.values():
        L.begin_episode()
        assert L.exploring and np.all(L.q_values_batch(probe) == 0.0)
        L.update([0.2], 0, -1.0, [1.5], 1, False, allowed_next=[1, 1])
        L.update([1.5], 1, -1.0, [2.5], 0, True)
        L.end_episode()
        assert not L.exploring
    greedy, model = learners['greedy'], learners['model']
    deployed = greedy.q_values_batch(probe, explore=False)
    assert np.allclose(greedy.q_values_batch(probe), deployed)
    assert deployed[0, 0] == pytest.approx(-1.0 + 0.9 * -1.0)
    assert not np.allclose(model.q_values_batch(probe), deployed)
    # within an episode the values are those of its start; the next one sees its steps
    greedy.begin_episode()
    greedy.update([0.2], 1, -0.5, [2.5], 0, True)
    assert greedy.q_values_batch(probe)[0, 1] == pytest.approx(deployed[0, 1])
    greedy.end_episode()
    assert greedy.q_values_batch(probe)[0, 1] == pytest.approx(-0.5)
    with pytest.raises(ValueError, match='exploit_values'):
        RVMTD(k, exploit_values='cells', **opts)


def test_explore_share_spreads_exploring_episodes_over_those_after_the_trigger():
    k = StateActionKernel(GaussianKernel([1.0]), TableActionKernel(np.eye(2)))
    opts = dict(nu=0.1, gamma=0.9, targets='joint', optimistic_value=0.0, explore_goals=2,
                exploit_values='greedy', explore_values='cells', greedy_values='cells',
                explore_cell=1.0)
    plain, shared = RVMTD(k, **opts), RVMTD(k, explore_share=0.25, **opts)
    turns = {id(plain): [], id(shared): []}
    for L in (plain, shared):
        for _ in range(10):
            L.begin_episode()
            turns[id(L)].append(L.exploring)
            L.update([0.2], 0, -1.0, [1.5], 1, False)
            L.update([1.5], 1, -1.0, [2.5], 0, True)
            L.end_episode()
    assert turns[id(plain)] == [True, True] + [False] * 8
    # episodes 3, 7 (k = 3, 7: floor((k + 1) / 4) steps up) explore again, the rest exploit
    assert turns[id(shared)] == [True, True, False, True, False, False, False, True, False,
                                 False]
    assert shared.acts_greedily and not shared.exploring  # k = 10: floor(11/4) == floor(10/4)
    with pytest.raises(ValueError, match='explore_share'):
        RVMTD(k, explore_share=1.5, **opts)


def test_an_explore_share_turn_is_the_episode_start_s_whatever_other_robots_end():
    from rvmtd_core.learner import SharedLearner

    k = StateActionKernel(GaussianKernel([1.0]), TableActionKernel(np.eye(2)))
    L = RVMTD(k, nu=0.1, gamma=0.9, targets='joint', optimistic_value=0.0, explore_goals=1,
              exploit_values='greedy', explore_values='cells', greedy_values='cells',
              explore_cell=1.0, explore_share=0.5)
    shared = SharedLearner(L)
    a, b = shared.view(), shared.view()
    for v in (a, b):  # episodes 0 and 1, both reach the goal
        v.begin_episode()
        v.update([0.2], 0, -1.0, [1.5], 0, True)
    a.end_episode()
    b.end_episode()
    a.begin_episode()  # episode 2: exploits (floor(3/2) == floor(2/2))
    b.begin_episode()  # episode 3: explores
    seen = {}
    for name, v in (('a', a), ('b', b)):
        seen[name] = v._run(lambda: L.exploring)
    assert seen == {'a': False, 'b': True}
    b.update([0.2], 0, -1.0, [1.5], 0, True)
    b.end_episode()  # 3 episodes ended: a's turn stays its own
    assert not a._run(lambda: L.exploring)
    a.update([0.2], 0, -1.0, [1.5], 0, True)
    a.end_episode()


def test_rvmtd_and_gptd_deploy_the_kernel_refinement_from_their_options(tmp_path):
    from rvmtd_core.gptd import GPTD

    k = StateActionKernel(GaussianKernel([1.0]), TableActionKernel(np.eye(2)))
    made = [RVMTD(k, nu=0.1, gamma=0.9, targets='joint', optimistic_value=0.0,
                  greedy_values='cells', explore_cell=1.0, greedy_kernel=0.1),
            GPTD(k, gamma=0.9, greedy_values='cells', explore_cell=1.0, greedy_kernel=0.1)]
    for L in made:
        L.begin_episode()
        L.update([0.2], 0, -1.0, [1.5], 1, False, allowed_next=[1, 1])
        L.update([1.5], 1, -1.0, [2.5], 0, True)
        L.end_episode()
        L.begin_episode()
        L.update([0.8], 0, -1.0, [1.9], 0, True)
        L.end_episode()
        assert L.q_values([0.2], explore=False)[0] == pytest.approx(-1.0 + 0.9 * -1.0)
        assert L.q_values([0.8], explore=False)[0] == pytest.approx(-1.0)
        save_model(tmp_path / 'l.npz', L)
        again, _ = load_model(tmp_path / 'l.npz')
        assert again.q_values([0.2], explore=False)[0] == pytest.approx(-1.9)
    focused = [RVMTD(k, nu=0.1, targets='joint', optimistic_value=0.0, greedy_values='cells',
                     explore_cell=1.0, greedy_kernel=0.1, greedy_focus=0.25),
               GPTD(k, greedy_values='cells', explore_cell=1.0, greedy_kernel=0.1,
                    greedy_focus=0.25)]
    for L in focused:
        assert L.cell_model_.kernel_focus == 0.25
        save_model(tmp_path / 'f.npz', L)
        assert load_model(tmp_path / 'f.npz')[0].cell_model_.kernel_focus == 0.25
    with pytest.raises(ValueError, match='greedy_focus'):
        RVMTD(k, greedy_focus=2.0)


def _line(goal_bound):
    """Cells of 1 m on a line, states at their centres: heading 0 (left) tried from cells
    1-8, a terminal step tried from cell 0; heading 1 (right) tried from cells 0-7, so
    cell 8's is the only untried pair."""
    from rvmtd_core.cellmodel import CellModel
    m = CellModel(2, 0.9, [1.0], optimistic=0.0, goal_bound=goal_bound)
    m.add([0.5], 0, -1.0, [0.5], True)
    for c in range(1, 9):
        m.add([c + 0.5], 0, -1.0, [c - 0.5], False)
    for c in range(8):
        m.add([c + 0.5], 1, -1.0, [c + 1.5], False)
    return m


def test_goal_bound_values_an_untried_pair_by_the_fewest_steps_to_the_goal(tmp_path):
    g = 0.9

    def steps(n):  # n steps of reward -1
        return -(1 - g ** n) / (1 - g)
    free, bound = _line(False), _line(True)
    # cell 8: 8 m from the goal state less half a cell, at 1 m a step
    assert bound.untried_bound([[8]])[0] == pytest.approx(steps(7.5))
    assert bound.untried_bound([[0]])[0] == pytest.approx(0.0)
    assert bound.explore_values([[20.5]])[0] == pytest.approx([steps(19.5)] * 2)
    assert free.explore_values([[20.5]])[0].tolist() == [0.0, 0.0]
    # from cell 5 the untried pair is 3 steps right, the goal 6 steps left: R-max drives to
    # the untried pair; bounded, it is worth 3 steps and then at least 7.5 more, so a step
    # right is best followed by the way back (1 + 7 steps)
    Q_free, Q_bound = free.explore_values([[5.5]])[0], bound.explore_values([[5.5]])[0]
    assert bound.explore_values([[20.5], [5.5], [0.5]]) == pytest.approx(np.vstack(
        [bound.explore_values([[x]]) for x in (20.5, 5.5, 0.5)]))
    assert Q_free[1] == pytest.approx(steps(3), abs=1e-3)
    # (left, the next cell's best is back to the untried pair)
    assert Q_free[0] == pytest.approx(steps(5), abs=1e-3)
    assert steps(3) + g ** 3 * steps(7.5) < steps(8)
    assert Q_bound[1] == pytest.approx(steps(8), abs=1e-3)
    assert Q_bound[0] == pytest.approx(steps(6), abs=1e-3)
    assert np.argmax(Q_free) == 1 and np.argmax(Q_bound) == 0
    # no bound before a terminal step
    from rvmtd_core.cellmodel import CellModel
    early = CellModel(2, 0.9, [1.0], goal_bound=True)
    early.add([0.5], 1, -1.0, [1.5], False)
    assert early.explore_values([[9.5]])[0].tolist() == [0.0, 0.0]
    # the goal states and the step's bounds go into the file and come back
    again = CellModel(2, 0.9, [1.0], goal_bound=True)
    again.set_arrays(bound.to_arrays())
    assert again.explore_values([[5.5]])[0] == pytest.approx(Q_bound, abs=1e-6)
    arrays = bound.to_arrays()
    arrays[CellModel.PREFIX + 'step'] = np.array([1.0])
    with pytest.raises(ValueError, match='goal states or step'):
        CellModel(2, 0.9, [1.0], goal_bound=True).set_arrays(arrays)


def test_rvmtd_explores_with_the_goal_bound_from_its_option(tmp_path):
    L = _cells_learner(explore_cell=1.0, explore_goal_bound=True)
    L.begin_episode()
    L.update([0.5], 0, -1.0, [0.5], 0, True)
    L.end_episode()
    L.begin_episode()
    L.update([1.5], 0, -1.0, [0.5], 0, False, allowed_next=[1, 1])
    L.end_episode()
    # one step of 1 m seen, the goal left from 0.5: a cell 5 m on is 4.5 steps away
    g = 0.9
    assert L.q_values([5.5]) == pytest.approx([-(1 - g ** 4.5) / (1 - g)] * 2)
    path = tmp_path / 'm.npz'
    save_model(path, L)
    assert load_model(path)[0].q_values([5.5]) == pytest.approx(L.q_values([5.5]))
    k = StateActionKernel(GaussianKernel([1.0]), TableActionKernel(np.eye(2)))
    with pytest.raises(ValueError, match='explore_goal_bound'):
        RVMTD(k, nu=0.1, optimistic_value=0.0, explore_goal_bound=True)


def test_a_known_goal_region_bounds_untried_pairs_before_any_goal_is_reached(tmp_path):
    from rvmtd_core.cellmodel import CellModel
    g = 0.9

    def steps(n):
        return -(1 - g ** n) / (1 - g)
    # cells of 1 m on a line, the goal within 1 m of 0.0; one step of 1 m seen, no goal yet
    m = CellModel(2, g, [1.0], goal_bound=True, goal=([0.0], 1.0))
    assert m.untried_bound([[9]])[0] == np.inf  # no step seen: no step length yet
    m.add([3.5], 1, -1.0, [4.5], False)
    # cell 9: its centre 9.5 m from the goal, less the radius, one step and half a cell
    assert m.untried_bound([[9]])[0] == pytest.approx(steps(7.0))
    assert m.untried_bound([[1]])[0] == pytest.approx(0.0)
    free = CellModel(2, g, [1.0], goal_bound=True)
    free.add([3.5], 1, -1.0, [4.5], False)
    assert free.untried_bound([[9]])[0] == np.inf
    # before the first goal R-max heads for the goal side: the untried pairs away from
    # the goal are worth less than those towards it
    near, far = m.explore_values([[2.5]])[0], m.explore_values([[12.5]])[0]
    assert near.max() > far.max()
    # once a terminal step is seen, the states it was taken from bound instead, though
    # the region's edge is nearer (the goal is approached from where it was reached)
    m.add([0.5], 0, -1.0, [0.2], True)
    assert m.untried_bound([[9]])[0] == pytest.approx(steps(8.5))


def test_rvmtd_takes_the_goal_region_from_its_option(tmp_path):
    L = _cells_learner(explore_cell=1.0, explore_goal_bound=True, explore_goal=[0.0, 1.0])
    assert L.config.explore_goal == (0.0, 1.0)
    L.begin_episode()
    L.update([1.5], 0, -1.0, [0.5], 0, False, allowed_next=[1, 1])
    L.end_episode()
    g = 0.9  # 5.5 m from the goal, less 1 m of radius, a 1 m step and half a cell
    assert L.q_values([5.5]) == pytest.approx([-(1 - g ** 3.0) / (1 - g)] * 2)
    path = tmp_path / 'm.npz'
    save_model(path, L)
    back = load_model(path)[0]
    assert back.config.explore_goal == (0.0, 1.0)
    assert back.q_values([5.5]) == pytest.approx(L.q_values([5.5]))
    with pytest.raises(ValueError, match='explore_goal needs explore_goal_bound'):
        _cells_learner(explore_cell=1.0, explore_goal=[0.0, 1.0])
    with pytest.raises(ValueError, match='explore_goal'):
        _cells_learner(explore_cell=1.0, explore_goal_bound=True, explore_goal=[0.0, -1.0])
    with pytest.raises(ValueError, match='explore_goal must hold 2 numbers'):
        _cells_learner(explore_cell=1.0, explore_goal_bound=True, explore_goal=[0.0, 0.0, 1.0])


def test_reward_radius_lowers_an_untried_heading_that_failed_nearby(tmp_path):
    from rvmtd_core.cellmodel import CellModel

    def model(radius):
        m = CellModel(2, 0.9, [1.0], optimistic=0.0, reward_radius=radius)
        m.add([2.9], 1, -100.0, [2.95], False)   # heading 1 runs into a wall from cell 2
        m.add([1.1], 1, -1.0, [1.6], False)      # and is clear from cell 1
        m.add([3.2], 0, -1.0, [2.7], False)      # cell 3 seen, heading 1 untried there
        return m
    near, free = model([0.7]), model(None)
    # cell 3's centre is 0.6 from the wall step: its untried heading 1 expects -100, 99
    # below the best step's -1; heading 0 was tried; cell 0 is near the clear step only
    Q = near.explore_values([[3.5], [0.5], [5.5]])
    assert Q[0, 1] == pytest.approx(-99.0)
    assert Q[0, 0] == pytest.approx(free.explore_values([[3.5]])[0, 0])
    assert Q[1].tolist() == pytest.approx([0.0, 0.0])      # never entered, nothing bad near
    assert Q[2].tolist() == pytest.approx([0.0, 0.0])      # nothing near at all
    assert free.explore_values([[3.5]])[0, 1] == 0.0
    # with a radius of 2.5, cell 4 (never entered, 1.6 from the wall step, 3.4 from the
    # clear one) expects the wall; cell 3 averages both steps of heading 1
    wide = model([2.5])
    assert wide.explore_values([[4.5]])[0, 1] == pytest.approx(-100.0 - -1.0)
    # cells entered and never entered read together as each alone
    mixed = [[4.5], [3.5], [0.5], [1.5], [9.5]]
    assert wide.explore_values(mixed) == pytest.approx(
        np.vstack([wide.explore_values([x]) for x in mixed]))
    assert wide.explore_values([[3.5]])[0, 1] == pytest.approx((-100.0 + -1.0) / 2 - -1.0)
    again = CellModel(2, 0.9, [1.0], reward_radius=[0.7])
    again.set_arrays(near.to_arrays())
    assert again.explore_values([[3.5], [0.5]]) == pytest.approx(Q[:2])
    arrays = near.to_arrays()
    arrays[CellModel.PREFIX + 'near'] = arrays[CellModel.PREFIX + 'near'][:1]
    with pytest.raises(ValueError, match='nearby rewards'):
        CellModel(2, 0.9, [1.0], reward_radius=[0.7]).set_arrays(arrays)


def test_rvmtd_takes_the_reward_radius_from_its_option(tmp_path):
    L = _cells_learner(explore_cell=1.0, explore_reward_radius=0.7)
    L.begin_episode()
    L.update([2.9], 1, -100.0, [2.95], 1, False)
    L.update([2.95], 0, -1.0, [1.6], 0, False)
    L.end_episode()
    assert L.q_values([3.5])[1] == pytest.approx(-99.0)
    save_model(tmp_path / 'm.npz', L)
    assert load_model(tmp_path / 'm.npz')[0].q_values([3.5]) == pytest.approx(L.q_values([3.5]))
    k = StateActionKernel(GaussianKernel([1.0]), TableActionKernel(np.eye(2)))
    with pytest.raises(ValueError, match='explore_reward_radius'):
        RVMTD(k, nu=0.1, optimistic_value=0.0, explore_reward_radius=0.5)


def _square(nominal):
    """Cells of 1 m in the plane, 8 compass headings, states at the centres: A (0, 0)
    north to C (0, 1), C east to D (1, 1), D south to B (1, 0), B east into the goal
    (terminal, reward 0 as it ends); every other step reward -1. East from A, never
    driven, is one step to B."""
    from rvmtd_core.cellmodel import CellModel, compass_step
    m = CellModel(8, 0.9, [1.0, 1.0], optimistic=0.0,
                  nominal_step=None if not nominal else compass_step(1.0, 8, 2))
    for s, a, s2 in (((0.5, 0.5), 2, (0.5, 1.5)), ((0.5, 1.5), 0, (1.5, 1.5)),
                     ((1.5, 1.5), 6, (1.5, 0.5))):
        m.add(s, a, -1.0, s2, False, [1] * 8)
    m.add((1.5, 0.5), 0, 0.0, (2.5, 0.5), True)
    return m


def test_compass_step_moves_along_each_heading_over_the_position():
    from rvmtd_core.cellmodel import compass_step
    d = compass_step(0.5, 8, 3)
    assert d.shape == (8, 3) and not d[:, 2].any()
    assert d[0].tolist() == pytest.approx([0.5, 0.0, 0.0])
    assert d[2].tolist() == pytest.approx([0.0, 0.5, 0.0], abs=1e-12)
    assert d[5].tolist() == pytest.approx([-0.5 / np.sqrt(2)] * 2 + [0.0])
    with pytest.raises(ValueError, match='two position dimensions'):
        compass_step(0.5, 8, 1)


def test_nominal_step_values_an_untried_heading_by_the_cell_its_step_ends_in(tmp_path):
    from rvmtd_core.cellmodel import CellModel
    g = 0.9
    plain, nominal = _square(False), _square(True)
    low = plain.rmax.pessimistic()
    A, C, D = [0.5, 0.5], [0.5, 1.5], [1.5, 1.5]
    QA = plain.greedy_values([A], None)[0]
    assert QA[2] == pytest.approx(-1.0 + g * (-1.0 + g * (-1.0 + g * 0.0)))
    assert QA[0] == pytest.approx(low)
    QA = nominal.greedy_values([A], None)[0]
    # east from A: one step to B, whose value is the goal step's
    assert QA[0] == pytest.approx(-1.0 + g * 0.0)
    # west from A ends in a cell never entered: the lower bound
    assert QA[4] == pytest.approx(low)
    # south-east from D (1.5, 1.5) + (0.71, -0.71) ends in the cell the goal step ended
    # in: that step's reward
    assert nominal.greedy_values([D], None)[0, 7] == pytest.approx(0.0)
    # from C, south-east is one step to B; but only where the values are read: the
    # fixed point keeps untried pairs at the bound, so north from A, to C, is still worth
    # the way driven
    assert nominal.greedy_values([C], None)[0, 7] == pytest.approx(-1.0 + g * 0.0)
    assert QA[2] == pytest.approx(-1.0 + g * (-1.0 + g * (-1.0 + g * 0.0)))
    # read from where the robot stands, not from the cell's centre: east from
    # (0.9, 0.5) ends at (1.9, 0.5), still B; from (0.05, 0.95) north-east ends at
    # (0.76, 1.66), C
    assert nominal.greedy_values([[0.9, 0.5]], None)[0, 0] == pytest.approx(-1.0)
    assert nominal.greedy_values([[0.05, 0.95]], None)[0, 1] == pytest.approx(
        -1.0 + g * (-1.0 + g * (-1.0 + g * 0.0)))
    # the held values (training's) are those of the data alone
    nominal.hold()
    assert nominal.greedy_values([A], None, held=True)[0] == pytest.approx(
        plain.greedy_values([A], None)[0])
    assert nominal.greedy_values([A], None)[0] == pytest.approx(QA)
    # R-max's optimistic values are not changed by it
    assert np.array_equal(plain.explore_values([A, C, D]), nominal.explore_values([A, C, D]))
    # the goal steps' ends go into the model file and come back
    again = CellModel(8, g, [1.0, 1.0], optimistic=0.0, nominal_step=nominal.nominal_step)
    again.set_arrays(nominal.to_arrays())
    assert again.greedy_values([D], None)[0] == pytest.approx(
        nominal.greedy_values([D], None)[0])
    arrays = nominal.to_arrays()
    arrays[CellModel.PREFIX + 'goal_reward'] = np.array([0.0, -1.0])
    with pytest.raises(ValueError, match='goal ends'):
        again.set_arrays(arrays)


def test_rvmtd_and_gptd_value_untried_headings_by_a_step_from_their_option(tmp_path):
    from rvmtd_core.gptd import GPTD
    from rvmtd_ros.experiment import nav_kernel_parts

    k = StateActionKernel(GaussianKernel([1.0, 1.0]), nav_kernel_parts()[0])
    made = [RVMTD(k, nu=0.1, gamma=0.9, targets='joint', optimistic_value=0.0,
                  greedy_values='cells', explore_cell=1.0, greedy_step=1.0),
            GPTD(k, gamma=0.9, greedy_values='cells', explore_cell=1.0, greedy_step=1.0)]
    for L in made:
        L.begin_episode()
        L.update([0.5, 0.5], 2, -1.0, [0.5, 1.5], 0, False, allowed_next=[1] * 8)
        L.update([0.5, 1.5], 0, -1.0, [1.5, 1.5], 6, False, allowed_next=[1] * 8)
        L.update([1.5, 1.5], 6, -1.0, [1.5, 0.5], 0, False, allowed_next=[1] * 8)
        L.update([1.5, 0.5], 0, 0.0, [2.5, 0.5], 0, True)
        L.end_episode()
        assert L.q_values([0.5, 0.5], explore=False)[0] == pytest.approx(-1.0)
        save_model(tmp_path / 'm.npz', L)
        again, _ = load_model(tmp_path / 'm.npz')
        assert again.q_values([0.5, 0.5], explore=False)[0] == pytest.approx(-1.0)
    with pytest.raises(ValueError, match='greedy_step'):
        RVMTD(k, greedy_step=-0.5)


def _optimism_turns(options, goal_at, episodes, read):
    """``read(learner)`` at the start of each of ``episodes`` two-step episodes of a 1-D
    RVMTD that explores and deploys on cells and stops its optimism at ``explore_goals``,
    each episode from ``goal_at`` on ending at the goal; returns the list of readings."""
    k = StateActionKernel(GaussianKernel([1.0]), TableActionKernel(np.eye(2)))
    L = RVMTD(k, **{**_OPTIMISM_OPTS, **options})
    turns = []
    for e in range(episodes):
        L.begin_episode()
        turns.append(read(L))
        L.update([0.2], 0, -1.0, [1.5], 1, False)
        L.update([1.5], 1, -1.0, [2.5], 0, e >= goal_at)
        L.end_episode()
    return turns


_OPTIMISM_OPTS = dict(nu=0.1, gamma=0.9, targets='joint', optimistic_value=0.0,
                      exploit_values='greedy', explore_values='cells',
                      greedy_values='cells', explore_cell=1.0)


def test_explore_episodes_stops_the_optimism_from_that_episode_once_a_goal_was_reached():
    opts = dict(explore_goals=5, explore_episodes=3)
    turns = {name: _optimism_turns(opts, goal_at, 7, lambda L: L.exploring)
             for name, goal_at in (('goal every episode', 0), ('goal from episode 4', 4),
                                   ('never a goal', 99))}
    # 5 goals would take until episode 5; from episode 3 on one goal is enough
    assert turns['goal every episode'] == [True] * 3 + [False] * 4
    # no goal before episode 4: it explores until one is reached, then stops
    assert turns['goal from episode 4'] == [True] * 5 + [False] * 2
    assert turns['never a goal'] == [True] * 7
    k = StateActionKernel(GaussianKernel([1.0]), TableActionKernel(np.eye(2)))
    with pytest.raises(ValueError, match='explore_episodes needs explore_goals'):
        RVMTD(k, explore_episodes=3, **{**_OPTIMISM_OPTS, 'exploit_values': 'model'})


def test_exploit_share_drives_the_deployed_values_in_its_share_of_episodes_before_the_stop():
    opts = dict(explore_goals=6, exploit_share=0.5)
    turns = {name: _optimism_turns(opts, goal_at, 11,
                                   lambda L: (L.exploring, L.acts_greedily))
             for name, goal_at in (('goal from episode 2', 2), ('never a goal', 99))}
    # no goal in episodes 0-1, so no exploiting episode before 3; then odd episodes
    # exploit until the 6th goal (episode 7's), after which the optimism has stopped
    explores = [t[0] for t in turns['goal from episode 2']]
    assert explores == [True, True, True, False, True, False, True, False, False, False,
                        False]
    assert [t[1] for t in turns['goal from episode 2']] == [not x for x in explores]
    assert turns['never a goal'] == [(True, False)] * 11
    k = StateActionKernel(GaussianKernel([1.0]), TableActionKernel(np.eye(2)))
    with pytest.raises(ValueError, match='exploit_share needs explore_goals'):
        RVMTD(k, exploit_share=0.5, **{**_OPTIMISM_OPTS, 'exploit_values': 'model'})


def _walled(free_space, wall=True):
    """Cells of 1 m, 4 compass actions (E, N, W, S); one goal step taken from (0.5, 4.5);
    the robot drove east along the row y = 1 from x = -3 to 2, every arrival's mask
    blocking north (``wall``: a wall above the cells x = -2..2 of that row)."""
    from rvmtd_core.cellmodel import CellModel
    m = CellModel(4, 0.9, [1.0, 1.0], goal_bound=True, goal=([0.5, 6.0], 1.0),
                  free_space=free_space)
    mask = [1, 0, 1, 1] if wall else [1, 1, 1, 1]
    for x in range(-3, 2):
        m.add([x + 0.5, 1.5], 0, -1.0, [x + 1.5, 1.5], False, mask)
    m.add([0.5, 4.5], 1, -1.0, [0.5, 5.2], True)
    return m


def test_the_free_space_bound_goes_around_the_walls_the_robot_sensed():
    from rvmtd_core.cellmodel import CellModel
    g = 0.9

    def bound(d):  # the goal bound of a cell d metres from a goal state (1 m steps)
        h = d - 0.5 * np.sqrt(2.0)
        return -(1 - g ** h) / (1 - g)
    below, above = [[0, 0]], [[0, 3]]
    straight, free = _walled(False), _walled(True)
    assert straight.untried_bound(below)[0] == pytest.approx(bound(4.0))
    # the wall's row is closed northwards from x = -2 to 2: the way goes round its end at
    # x = 3 (or -3): 3 east, 2 north, 1 west and 2 more to (1, 3), from which the goal
    # state is sqrt(2) m away
    assert free.untried_bound(below)[0] == pytest.approx(bound(8.0 + np.sqrt(2.0)))
    assert free.untried_bound(above)[0] == pytest.approx(straight.untried_bound(above)[0])
    # where nothing is blocked the way is the straight line (along a grid axis here)
    assert _walled(True, wall=False).untried_bound(below)[0] == pytest.approx(bound(4.0))
    # the grid is solved once an episode: a wall sensed now counts after release()
    late = CellModel(4, 0.9, [1.0, 1.0], goal_bound=True, goal=([0.5, 6.0], 1.0),
                     free_space=True)
    late.add([0.5, 4.5], 1, -1.0, [0.5, 5.2], True)
    late.add([0.5, 0.5], 0, -1.0, [1.5, 0.5], False, [1, 1, 1, 1])
    assert late.untried_bound(below)[0] == pytest.approx(bound(4.0))
    for x in range(-3, 2):
        late.add([x + 0.5, 1.5], 0, -1.0, [x + 1.5, 1.5], False, [1, 0, 1, 1])
    assert late.untried_bound(below)[0] == pytest.approx(bound(4.0))
    late.release()
    assert late.untried_bound(below)[0] == pytest.approx(bound(8.0 + np.sqrt(2.0)))
    # a model file keeps what the bound is made of
    back = CellModel(4, 0.9, [1.0, 1.0], goal_bound=True, goal=([0.5, 6.0], 1.0),
                     free_space=True)
    back.set_arrays(free.to_arrays())
    assert back.untried_bound(below)[0] == pytest.approx(free.untried_bound(below)[0])
    with pytest.raises(ValueError, match='free_space needs goal_bound'):
        CellModel(4, 0.9, [1.0, 1.0], free_space=True)
    with pytest.raises(ValueError, match='two state dimensions'):
        CellModel(2, 0.9, [1.0], goal_bound=True, free_space=True)
    with pytest.raises(ValueError, match='explore_free_space needs explore_goal_bound'):
        _cells_learner(explore_cell=1.0, explore_free_space=True)


def test_rvmtd_can_drop_the_free_space_bound_once_the_optimism_stops():
    k = StateActionKernel(GaussianKernel([1.0, 1.0]), TableActionKernel(np.eye(4)))

    def learner(after_stop):
        return RVMTD(k, nu=0.1, gamma=0.9, targets='joint', optimistic_value=0.0,
                     novelty='visits', novelty_cell=0.5, explore_values='cells',
                     explore_cell=1.0, explore_goal_bound=True, explore_goal=[0.5, 6.0, 1.0],
                     explore_free_space=True, free_space_after_stop=after_stop,
                     explore_goals=2, explore_share=1.0)

    def episode(L, wall):
        L.begin_episode()
        if wall:  # east along y = 1.5, every arrival's mask blocking north
            for x in range(-3, 2):
                L.update([x + 0.5, 1.5], 0, -1.0, [x + 1.5, 1.5], 0, False,
                         allowed_next=[1, 0, 1, 1])
        L.update([0.5, 4.5], 1, -1.0, [0.5, 5.2], 0, True)
        L.end_episode()

    g = 0.9

    def bound(d):
        return -(1 - g ** (d - 0.5 * np.sqrt(2.0))) / (1 - g)
    below = [0.5, 0.5]
    for after_stop in (True, False):
        L = learner(after_stop)
        episode(L, wall=True)
        assert L.exploring and L.q_values(below).max() == pytest.approx(
            bound(8.0 + np.sqrt(2.0)))
        episode(L, wall=False)  # the second goal: the optimism stops, every episode
        assert L.exploring      # still explores (explore_share 1)
        expected = bound(8.0 + np.sqrt(2.0)) if after_stop else bound(4.0)
        assert L.q_values(below).max() == pytest.approx(expected)


def test_goal_step_takes_a_heading_one_step_into_the_goal_near_the_best():
    """``goal_step``: at the deployed read, a heading whose nominal step ends the margin
    inside the goal region, and whose value is within one step of the best, goes above
    every other; more than a step below the best, or too near the region's edge, it
    keeps its value; training's held read is left alone."""
    from rvmtd_core.cellmodel import CellModel, compass_step
    step = compass_step(1.0, 8, 2)
    # from (1.5, 0.5) east ends at (2.5, 0.5), 0.5 inside the goal region of radius 1
    # around (3.0, 0.5); north-east and south-east end 1.06 from its centre, outside
    m = CellModel(8, 0.9, [1.0, 1.0], optimistic=0.0, nominal_step=step,
                  goal=((3.0, 0.5), 1.0), goal_step=0.2)
    S = np.array([[1.5, 0.5]])
    Q = np.array([[-1.5, -1.0, -3.0, -3.0, -3.0, -3.0, -3.0, -1.2]])
    lifted = m._goal_steps(S, Q.copy())
    assert lifted[0, 0] == pytest.approx(-1.5 + 2.0) and int(np.argmax(lifted[0])) == 0
    assert np.array_equal(lifted[0, 1:], Q[0, 1:])
    far_below = Q.copy()
    far_below[0, 0] = -2.5
    assert np.array_equal(m._goal_steps(S, far_below.copy()), far_below)
    edge = CellModel(8, 0.9, [1.0, 1.0], optimistic=0.0, nominal_step=step,
                     goal=((3.0, 0.5), 1.0), goal_step=0.6)
    assert np.array_equal(edge._goal_steps(S, Q.copy()), Q)
    # through the read: in a cell never entered, the values are the fallback's
    assert int(np.argmax(m.greedy_values(S, lambda X: Q.copy())[0])) == 0
    assert int(np.argmax(m.greedy_values(S, lambda X: Q.copy(), held=True)[0])) == 1
    plain = CellModel(8, 0.9, [1.0, 1.0], optimistic=0.0, nominal_step=step,
                      goal=((3.0, 0.5), 1.0))
    assert int(np.argmax(plain.greedy_values(S, lambda X: Q.copy())[0])) == 1
    with pytest.raises(ValueError, match='goal_step needs nominal_step and goal'):
        CellModel(8, 0.9, [1.0, 1.0], goal=((3.0, 0.5), 1.0), goal_step=0.2)
    k = StateActionKernel(GaussianKernel([1.0, 1.0]), TableActionKernel(np.eye(8)))
    with pytest.raises(ValueError, match='greedy_goal_step needs greedy_step'):
        RVMTD(k, nu=0.1, optimistic_value=0.0, greedy_values='cells', greedy_goal_step=0.2)
    # without a goal region it has nothing to act on
    L = RVMTD(k, nu=0.1, optimistic_value=0.0, greedy_values='cells', greedy_step=0.5,
              greedy_goal_step=0.2)
    assert L.cell_model_.goal_step is None
    L = RVMTD(k, nu=0.1, optimistic_value=0.0, greedy_values='cells', explore_values='cells',
              greedy_step=0.5, explore_goal_bound=True, explore_goal=(3.0, 0.5, 1.0),
              greedy_goal_step=0.2)
    assert L.cell_model_.goal_step == 0.2
