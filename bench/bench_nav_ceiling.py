"""What the paper's kernel can represent on the navigation task, learning aside.

It builds the optimal action values ``Q*`` of a world from a geodesic distance field (fewest
compass steps to the goal radius over the free space inflated by the robot's radius, on
the map's cells, 8-connected), fits the RVM to them on an ALD dictionary of sampled pairs
with the given kernel, and rolls the fitted greedy policy out headless from fixed starts,
against the optimal steps of ``sim_bridge.planning``. Two cases:

- ``collisions``: every heading is a choice, a step into an obstacle costs -100 (the
  paper's task as the learner sees it without an action mask);
- ``masked``: headings into an obstacle are left out of the fit and of the choice (the
  environment's and learner's default action mask).

If the fitted ``Q*`` itself cannot reach the goal, no amount of learning with that
kernel will. A third line rolls out the step field itself (the heading whose 0.5 m lands
on the fewest remaining steps, no fit), with and without the mask: what a policy that
knows the map gets in this simulator. A last line rolls out the optimum of the task's own
step model (:mod:`rvmtd_ros.optimum`), the reference every figure here is measured against
(steps / optimum, with steps / the disc-lattice count of ``sim_bridge.planning`` beside it),
and says what building it cost.

    .venv/bin/python bench/bench_nav_ceiling.py --world s1
    .venv/bin/python bench/bench_nav_ceiling.py --world s2 --variance 0.5
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from rvmtd_core.kernels import GaussianKernel, StateActionKernel, compass_action_kernel
from rvmtd_core.rvmtd import RVMTD
from rvmtd_core.sparse_bayes import FastRVM
from rvmtd_core.threads import limit_blas_threads
from rvmtd_ros.evaluate import evaluate_greedy, evaluation_starts
from rvmtd_ros.nav_env import NavigationEnv
from rvmtd_ros.optimum import OptimumPolicy, optimum_for
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from sim_bridge.planning import COMPASS, clearance, segment_clear


def step_field(env):
    """Fewest compass steps from every map cell to the goal radius (inf where blocked)."""
    occ = env.occ_map
    R = env.world.robot.radius
    free = clearance(occ) > R + occ.resolution * 0.7072
    H, W = free.shape
    idx = -np.ones((H, W), dtype=int)
    idx[free] = np.arange(free.sum())
    rows, cols, w = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r0, r1 = np.meshgrid(np.arange(H), np.arange(W), indexing='ij')
        r2, c2 = r0 + dr, r1 + dc
        ok = (r2 >= 0) & (r2 < H) & (c2 >= 0) & (c2 < W)
        ok[ok] = free[r0[ok], r1[ok]] & free[r2[ok], c2[ok]]
        rows.append(idx[r0[ok], r1[ok]])
        cols.append(idx[r2[ok], c2[ok]])
        w.append(np.full(ok.sum(), occ.resolution * np.hypot(dr, dc)))
    n = int(free.sum())
    G = coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))),
                   shape=(n, n)).tocsr()
    gx, gy = env.task.goal
    xs, ys = occ.cell_to_world(*np.nonzero(free))
    src = np.nonzero(np.hypot(xs - gx, ys - gy) <= env.task.goal_radius)[0]
    field = np.full((H, W), np.inf)
    field[free] = np.ceil(dijkstra(G, directed=False, indices=src, min_only=True) / 0.5)
    return field, free


def steps_left(env, field, X):
    """Steps from points ``X (n, 2)`` to the goal on ``field``: 0 within the goal radius,
    inf where blocked."""
    occ, task = env.occ_map, env.task
    H, W = field.shape
    r, c = occ.world_to_cell(X[:, 0], X[:, 1])
    n = field[np.clip(r, 0, H - 1), np.clip(c, 0, W - 1)]
    at = np.hypot(X[:, 0] - task.goal[0], X[:, 1] - task.goal[1]) <= task.goal_radius
    return np.where(at, 0.0, n)


def sample_states(env, field, free, n, rng, oversample=20):
    """``n`` free states of the start region from which the goal can be reached, from
    ``oversample * n`` uniform draws."""
    x0, y0, x1, y1 = env.world_task.start_region
    P = rng.uniform([x0, y0], [x1, y1], size=(oversample * n, 2))
    r, c = env.occ_map.world_to_cell(P[:, 0], P[:, 1])
    H, W = free.shape
    ok = free[np.clip(r, 0, H - 1), np.clip(c, 0, W - 1)]
    ok &= np.isfinite(steps_left(env, field, P))
    return P[ok][:n]


def optimal_q(env, field, P, gamma):
    """``Q*`` of every (point, heading) and whether the heading's step is clear."""

    def value(X):
        n = np.minimum(steps_left(env, field, X), env.task.max_steps)
        return -(1 - gamma ** n) / (1 - gamma)

    S = np.repeat(P, 8, axis=0)
    A = np.tile(np.arange(8), len(P))
    S2 = S + 0.5 * COMPASS[A]
    clear = segment_clear(env.occ_map, clearance(env.occ_map), S, S2, env.world.robot.radius)
    q = np.where(clear, -1 + gamma * value(S2), -100 + gamma * value(S))
    return S, A, q, clear


class FieldPolicy:
    """Greedy on the step field: ``Q(s, a)`` = minus the steps left after heading ``a``."""

    n_actions = 8

    def __init__(self, env, field):
        self.env, self.field = env, field

    def q_values(self, s, explore=False):
        n = steps_left(self.env, self.field, np.asarray(s, dtype=float)[None, :] + 0.5 * COMPASS)
        return -np.where(np.isfinite(n), n, 1e3)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--world', default='s1')
    ap.add_argument('--variance', type=float, default=1.0, help='state-kernel variance')
    ap.add_argument('--nu', type=float, default=0.1)
    ap.add_argument('--points', type=int, default=4000, help='sampled states')
    ap.add_argument('--starts', type=int, default=30)
    args = ap.parse_args(argv)
    gamma = 0.99
    env = NavigationEnv(args.world, action_mask=False)
    field, free = step_field(env)
    P = sample_states(env, field, free, args.points, np.random.default_rng(0))
    S, A, q, clear = optimal_q(env, field, P, gamma)
    t0 = time.perf_counter()
    opt = optimum_for(env)
    print(f'optimum of the step model: {opt.model.n_states} lattice states, built in '
          f'{opt.build_s:.1f} s ({opt.sweeps} sweeps), loaded in '
          f'{time.perf_counter() - t0:.1f} s', flush=True)
    starts = evaluation_starts(env, args.starts, optimum=opt)
    kernel = StateActionKernel(GaussianKernel((args.variance, args.variance)),
                               compass_action_kernel())
    print(f'world {args.world}, state variance {args.variance}, nu {args.nu}: '
          f'{len(P)} states, {1 - clear.mean():.0%} of the headings blocked')
    for case in ('collisions', 'masked'):
        t0 = time.perf_counter()
        use = clear if case == 'masked' else np.ones(len(S), dtype=bool)
        learner = RVMTD(kernel, nu=args.nu, gamma=gamma)
        for s, a in zip(S[use][:12000], A[use][:12000]):
            learner.dictionary.observe(s, a)
        Phi = learner.dictionary.features(S[use], A[use])
        learner.rvm = FastRVM(max_iter=5000)
        learner.rvm.fit(Phi, q[use])
        learner._publish_model()
        rmse = float(np.sqrt(np.mean((learner.predict(S[use], A[use]) - q[use]) ** 2)))
        Q = learner.q_values_batch(P, explore=False)
        Qs = q.reshape(-1, 8)
        if case == 'masked':
            m = clear.reshape(-1, 8)
            Q, Qs = np.where(m, Q, -np.inf), np.where(m, Qs, -np.inf)
        best = Qs[np.arange(len(P)), Q.argmax(1)] >= Qs.max(1) - 1e-6
        ev = evaluate_greedy(learner, starts=starts,
                             env=NavigationEnv(args.world, action_mask=case == 'masked'))
        print(f'  {case:10s} dictionary {len(learner.dictionary)}, relevance vectors '
              f'{learner.relevance_vectors}, rmse {rmse:.2f}, optimal heading chosen in '
              f'{best.mean():.0%} of states; greedy: {ev.summary()} '
              f'({time.perf_counter() - t0:.0f} s)', flush=True)
    for mask in (False, True):
        ev = evaluate_greedy(FieldPolicy(env, field), starts=starts,
                             env=NavigationEnv(args.world, action_mask=mask))
        print(f'  step field ({"masked" if mask else "no mask"}), no fit: {ev.summary()}',
              flush=True)
    menv = NavigationEnv(args.world)
    ev = evaluate_greedy(OptimumPolicy(opt, menv), starts=starts, env=menv)
    print(f'  optimum of the step model (masked): {ev.summary()}', flush=True)
    return 0


if __name__ == '__main__':
    limit_blas_threads()
    raise SystemExit(main())
