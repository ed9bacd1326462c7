"""The ceiling of a state kernel on the navigation task: the exact optimum fitted, no learning.

For each world and each state-kernel variance it samples free positions over the whole
map (where the goal can be reached), takes the exact ``Q*`` of the task's own step model
(:mod:`rvmtd_ros.optimum`) of the headings the action mask allows there, fits the RVM to
those values on an ALD dictionary of the sampled pairs, and rolls the fitted greedy policy
out headless from the 30 evaluation starts. The figures are those every learning bench
reports (greedy reach, mean steps / optimum over the starts reached, share within 10%):
what a learner with that kernel gets at best if it learned ``Q*`` exactly where it drove.
A kernel whose fitted optimum misses the goals caps every learner that uses it.

The robot's yaw and the sonar ring's phase are part of the step model's state but not of
the learner's: each sampled position takes a random compass yaw and phase 0, so the fit
sees the spread those leave in ``Q*``, as a learner does. A heading whose step leads where
the goal is out of reach is valued as an episode that times out (``max_steps`` steps), the
lowest return a learner observes without collisions, not at the lattice's floor of
``-max|r| / (1 - gamma)``.

    .venv/bin/python bench/bench_exact_ceiling.py --worlds s1 s2 gen1 gen2 gen3 \
        --variances 1.0 0.25
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from bench_nav import world_path
from rvmtd_core.kernels import GaussianKernel, StateActionKernel, compass_action_kernel
from rvmtd_core.rvmtd import RVMTD
from rvmtd_core.sparse_bayes import FastRVM
from rvmtd_core.threads import limit_blas_threads
from rvmtd_ros.evaluate import evaluate_greedy, evaluation_starts
from rvmtd_ros.experiment import nav_kernel_parts
from rvmtd_ros.nav_env import NavigationEnv
from rvmtd_ros.optimum import optimum_for
from scipy.linalg import solve_triangular
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from sim_bridge.planning import clearance


def sample_optimum(env, opt, n, rng, oversample=8):
    """``n`` free positions with a reachable goal, each with a random compass yaw: their
    states ``(n, 2)``, the exact ``Q*`` ``(n, 8)`` (floored at a timed-out episode's return)
    and the lattice's action mask."""
    occ = env.occ_map
    free = clearance(occ) > env.world.robot.radius + occ.resolution
    H, W = free.shape
    x0, y0 = occ.cell_to_world(0, 0)
    x1, y1 = occ.cell_to_world(H - 1, W - 1)
    lo, hi = np.minimum([x0, y0], [x1, y1]), np.maximum([x0, y0], [x1, y1])
    P = rng.uniform(lo, hi, size=(oversample * n, 2))
    r, c = occ.world_to_cell(P[:, 0], P[:, 1])
    P = P[free[np.clip(r, 0, H - 1), np.clip(c, 0, W - 1)]]
    S, Q, M = [], [], []
    st = opt.model.s
    floor = -(1 - st.gamma ** st.max_steps) / (1 - st.gamma) * abs(st.step_reward)
    for x, y in P:
        pose = (float(x), float(y), float(rng.integers(8)) * np.pi / 4)
        if opt.steps(pose, 0) is None:
            continue  # the goal is out of reach within the step limit
        S.append((x, y))
        Q.append(np.maximum(opt.q_values(pose), floor))
        M.append(opt.allowed(opt.lattice(pose, 0)))
        if len(S) == n:
            break
    return np.array(S), np.array(Q), np.array(M)


def masked_pairs(S, Q, M, variance, nu, shift=0.0):
    """The allowed (state, heading) pairs of the samples, their ``Q*``, and an RVMTD
    learner of the paper's kernel with the given state variance (its state kernel at the
    afterstates ``shift`` metres along each heading when ``shift`` > 0, as the navigation
    default's) whose ALD dictionary has seen them: ``(learner, states, actions, values)``."""
    _, shifts = nav_kernel_parts(action_shift=shift)
    kernel = StateActionKernel(GaussianKernel((variance, variance)), compass_action_kernel(),
                               action_shifts=shifts)
    learner = RVMTD(kernel, nu=nu)
    keep = M.reshape(-1)
    Sa = np.repeat(S, 8, axis=0)[keep]
    A = np.tile(np.arange(8), len(S))[keep]
    for s, a in zip(Sa, A):
        learner.dictionary.observe(s, a)
    return learner, Sa, A, Q.reshape(-1)[keep]


def _rvm(noise):
    """A fast RVM for one batch fit: noise estimated (``noise`` empty) or fixed."""
    if not noise:
        return FastRVM(max_iter=5000)
    return FastRVM(max_iter=5000, fit_noise=False, noise_var=float(noise))


def fit_ceiling(S, Q, M, variance, nu, fit='rvm', shift=0.0):
    """A model of the masked ``Q*`` values on an ALD dictionary of the pairs, in one batch.

    :param fit: ``'rvm'``, the fast RVM with its noise estimated (RVMTD's fit);
        ``'rvm:V'``, with the noise variance fixed at ``V``; ``'sor:V'``, the dense
        subset-of-regressors GP posterior mean on the same dictionary with noise variance
        ``V`` (every entry a basis, the prior ``w ~ N(0, K^-1)``: GPTD's kind of fit);
        ``'wrvm'`` / ``'wrvm:V'``, the fast RVM on the dictionary's whitened basis
        ``Phi L^-T`` (``K = L L^T``): the relevance determination acts on the coordinates
        of the dictionary's span in an orthonormal basis of the kernel's feature space, so
        that with every coordinate kept it is the dense fit's prior.
    """
    learner, Sa, A, y = masked_pairs(S, Q, M, variance, nu, shift)
    D = learner.dictionary
    Phi = D.features(Sa, A)
    kind, _, noise = fit.partition(':')
    if kind == 'sor':
        K = D.features(D.states_, D.actions_)
        w = np.linalg.solve(Phi.T @ Phi + float(noise) * K + 1e-9 * np.eye(len(D)), Phi.T @ y)
        learner.rv_states_, learner.rv_actions_ = D.states_.copy(), D.actions_.copy()
        learner.rv_weights_, learner.offset_ = w, 0.0
        pred = Phi @ w
    elif kind == 'wrvm':
        K = D.features(D.states_, D.actions_)
        L = np.linalg.cholesky(K + 1e-9 * np.eye(len(D)))
        Psi = solve_triangular(L, Phi.T, lower=True).T
        rvm = _rvm(noise)
        rvm.fit(Psi, y)
        u = np.zeros(len(D))
        u[rvm.relevant_] = rvm.weights_
        w = solve_triangular(L.T, u, lower=False)
        learner.rv_states_, learner.rv_actions_ = D.states_.copy(), D.actions_.copy()
        learner.rv_weights_, learner.offset_ = w, 0.0
        pred = Phi @ w
        print(f'    whitened coordinates kept: {rvm.relevant_.size} of {len(D)}', flush=True)
    elif kind == 'rvm':
        learner.rvm = _rvm(noise)
        learner.rvm.fit(Phi, y)
        learner._publish_model()
        pred = learner.predict(Sa, A)
    else:
        raise ValueError(f"--fits: {fit!r} is not 'rvm', 'rvm:V', 'sor:V', 'wrvm' or 'wrvm:V'")
    rmse = float(np.sqrt(np.mean((pred - y) ** 2)))
    return learner, rmse


class GeodesicFields:
    """Shortest-path distances over the map's free cells (8-connected, cells with
    clearance over ``margin``) from a set of source points: the oracle of a geodesic
    Gaussian kernel (Sugiyama et al. 2008), ``exp(-SP(s, c)^2 / (2 sigma^2))``, which a
    learner could only approximate from the transitions it observed."""

    def __init__(self, occ, margin=0.1):
        self.occ = occ
        free = clearance(occ) > margin
        H, W = free.shape
        idx = -np.ones((H, W), dtype=np.int64)
        idx[free] = np.arange(int(free.sum()))
        rows, cols, w = [], [], []
        for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
            r0, c0 = np.nonzero(free)
            r1, c1 = r0 + dr, c0 + dc
            ok = (r1 >= 0) & (r1 < H) & (c1 >= 0) & (c1 < W)
            r0, c0, r1, c1 = r0[ok], c0[ok], r1[ok], c1[ok]
            ok = free[r1, c1]
            rows.append(idx[r0[ok], c0[ok]])
            cols.append(idx[r1[ok], c1[ok]])
            w.append(np.full(int(ok.sum()), occ.resolution * np.hypot(dr, dc)))
        n = int(free.sum())
        self.graph = coo_matrix((np.concatenate(w), (np.concatenate(rows),
                                                     np.concatenate(cols))),
                                shape=(n, n)).tocsr()
        self.idx, self.free = idx, free

    def node(self, X):
        """The graph node of each point ``(n, 2)`` (its cell, or the nearest free cell
        of the 5 x 5 around it), -1 where there is none."""
        occ, (H, W) = self.occ, self.free.shape
        r, c = occ.world_to_cell(X[:, 0], X[:, 1])
        out = np.full(len(X), -1, dtype=np.int64)
        for k, (ri, ci) in enumerate(zip(r, c)):
            best = None
            for dr in range(-2, 3):
                for dc in range(-2, 3):
                    rr, cc = ri + dr, ci + dc
                    if 0 <= rr < H and 0 <= cc < W and self.idx[rr, cc] >= 0:
                        d = dr * dr + dc * dc
                        if best is None or d < best[0]:
                            best = (d, self.idx[rr, cc])
            out[k] = -1 if best is None else best[1]
        return out

    def distances(self, sources):
        """Distances ``(len(sources), nodes)`` from the points ``sources`` (inf where
        unreachable), float32."""
        nodes = self.node(sources)
        out = np.full((len(sources), self.graph.shape[0]), np.inf, dtype=np.float32)
        ok = nodes >= 0
        out[ok] = dijkstra(self.graph, directed=False, indices=nodes[ok])
        return out


class GeodesicModel:
    """``Q(s, a) = sum_i w_i k_geo(s, c_i) k_a(a, a_i)``, learner-like for
    :func:`~rvmtd_ros.evaluate.evaluate_greedy`."""

    def __init__(self, fields, dist, actions, table, variance, weights):
        self.fields, self.dist, self.actions, self.table = fields, dist, actions, table
        self.variance, self.weights = variance, weights
        self.n_actions = table.shape[0]

    def state_features(self, X):
        nodes = self.fields.node(np.atleast_2d(X))
        d = np.where(nodes[None, :] >= 0, self.dist[:, np.maximum(nodes, 0)], np.inf)
        return np.exp(-(d.T.astype(float) ** 2) / (2 * self.variance))  # (m, n)

    def features(self, X, A):
        return self.state_features(X) * self.table[np.asarray(A)][:, self.actions]

    def q_values(self, s, explore=False):
        ks = self.state_features(s)[0] * self.weights
        return ks @ self.table[self.actions, :]


def fit_geodesic(S, Q, M, variance, nu, fit, fields):
    """As :func:`fit_ceiling` with the geodesic Gaussian kernel of ``fields`` on the same
    (Euclidean ALD) dictionary: ``'sor:V'`` or ``'rvm'``/``'rvm:V'``."""
    learner, Sa, A, y = masked_pairs(S, Q, M, variance, nu)
    D = learner.dictionary
    table = learner.kernel.action_kernel.table
    model = GeodesicModel(fields, fields.distances(D.states_), D.actions_.copy(), table,
                          variance, None)
    Phi = model.features(Sa, A)
    kind, _, noise = fit.partition(':')
    if kind == 'sor':
        K = model.features(D.states_, D.actions_)
        K = 0.5 * (K + K.T)
        w = np.linalg.lstsq(Phi.T @ Phi + float(noise) * K + 1e-6 * np.eye(len(D)),
                            Phi.T @ y, rcond=None)[0]
        kept = len(D)
    else:
        rvm = _rvm(noise)
        rvm.fit(Phi, y)
        w = np.zeros(len(D))
        w[rvm.relevant_] = rvm.weights_
        kept = rvm.relevant_.size
    model.weights = w
    rmse = float(np.sqrt(np.mean((Phi @ w - y) ** 2)))
    return model, rmse, len(D), kept


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--worlds', nargs='+', default=['s1', 's2', 'gen1', 'gen2', 'gen3'])
    ap.add_argument('--variances', nargs='+', type=float, default=[1.0, 0.25])
    ap.add_argument('--nu', type=float, default=0.1, help='ALD threshold')
    ap.add_argument('--fits', nargs='+', default=['rvm'],
                    help="'rvm' (noise estimated), 'rvm:V' (noise variance V), 'sor:V' "
                         '(dense subset-of-regressors GP, noise variance V); geo-rvm, '
                         'geo-sor:V: the same with the geodesic Gaussian kernel of the map')
    ap.add_argument('--points', type=int, default=2000, help='sampled positions per world')
    ap.add_argument('--action-shift', type=float, default=0.0, metavar='METRES',
                    help="compare the states where each heading's step leads, METRES along "
                         "it (the navigation default's 0.5; 0: the paper's product kernel); "
                         'not with the geodesic fits')
    ap.add_argument('--starts', type=int, default=30)
    args = ap.parse_args(argv)
    print('| world | state variance | fit | dictionary | relevance vectors | rmse | greedy reach '
          '| steps / optimal | within 10% | fit s |')
    print('| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |', flush=True)
    for world in args.worlds:
        env = NavigationEnv(world_path(world))
        opt = optimum_for(env)
        starts = evaluation_starts(env, args.starts, optimum=opt)
        S, Q, M = sample_optimum(env, opt, args.points, np.random.default_rng(0))
        fields = None
        for var, fit in ((v, f) for v in args.variances for f in args.fits):
            t0 = time.perf_counter()
            if fit.startswith('geo-'):
                fields = fields or GeodesicFields(env.occ_map)
                learner, rmse, n_dict, kept = fit_geodesic(S, Q, M, var, args.nu, fit[4:],
                                                           fields)
            else:
                learner, rmse = fit_ceiling(S, Q, M, var, args.nu, fit, args.action_shift)
                n_dict, kept = len(learner.dictionary), learner.relevance_vectors
            fit_s = time.perf_counter() - t0
            ev = evaluate_greedy(learner, starts=starts, env=NavigationEnv(world_path(world)))
            f = ev.figures()
            print(f'| {world} | {var:g} | {fit} | {n_dict} | '
                  f'{kept} | {rmse:.2f} | {f["greedy_reach"]:.0%} | '
                  f'{f["greedy_steps_over_optimal"]:.2f} | {f["greedy_within_10pct"]:.0%} | '
                  f'{fit_s:.0f} |', flush=True)
    return 0


if __name__ == '__main__':
    limit_blas_threads()
    raise SystemExit(main())
