"""Which regression of the same navigation data gives values with the shape of ``V*``.

It trains GPTD headless on a world (``rvmtd-experiment --env nav-<world>``'s preset) and
records every transition, then fits models over one ALD dictionary of the visited pairs
(the paper's kernel, nu 0.1) in one batch and compares each fit's greedy value
``V = max_a Q`` with the exact ``V*`` of ``bench_nav_ceiling.py`` on sampled free states:
the correlation (the shape), the mean ``V - V*`` and the share of states whose greedy
heading is optimal (a third for a random clear heading). The values are those of the
exploring policy that made the data, so only their shape is expected to match ``V*``.

- ``TD rows``: one row per step, ``r_t = Q(x_t) - gamma Q(x_{t+1})`` (SARSA), noise on the
  rewards; with the RVM's own noise estimate and with the noise variance fixed at 1.
- ``joint rows`` (``RVMTD(targets='joint')``): the partial return to the episode's last
  pair equals ``Q(x_t) - gamma^k Q(x_last)``; terminal episodes give ``Q(x_t) = G_t``.
- ``oracle``: targets ``r_t + gamma V*(s_{t+1})``, what a perfect bootstrap would give.

    .venv/bin/python bench/bench_nav_fits.py --world s1 --episodes 40
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from bench_nav import train_headless
from bench_nav_ceiling import optimal_q, sample_states, step_field
from rvmtd_core.dictionary import ALDDictionary
from rvmtd_core.gptd import GPTD
from rvmtd_core.sparse_bayes import FastRVM
from rvmtd_core.threads import limit_blas_threads
from rvmtd_ros.nav_env import NavigationEnv


def record_gptd(world, seed, episodes):
    """Train GPTD; return its episodes as lists of ``(s, a, r, s', a' or -1, terminal)``."""
    episodes_seen = []
    begin, update = GPTD.begin_episode, GPTD.update

    def rec_begin(self):
        episodes_seen.append([])
        return begin(self)

    def rec_update(self, s, a, r, s2, a2, terminal, allowed_next=None):
        episodes_seen[-1].append((np.array(s, dtype=float), int(a), float(r),
                                  np.array(s2, dtype=float), -1 if a2 is None else int(a2),
                                  bool(terminal)))
        return update(self, s, a, r, s2, a2, terminal, allowed_next)

    GPTD.begin_episode, GPTD.update = rec_begin, rec_update
    try:
        _, learner, _ = train_headless(world, 'gptd', seed, episodes)
    finally:
        GPTD.begin_episode, GPTD.update = begin, update
    return episodes_seen, learner.kernel


def design(episodes, kernel, nu, gamma):
    """The dictionary and the rows of every model, as features against it."""
    D = ALDDictionary(kernel, nu)
    for ep in episodes:
        for s, a, *_ in ep:
            D.observe(s, a)
    flat = [tr for ep in episodes for tr in ep]
    S = np.array([t[0] for t in flat])
    A = np.array([t[1] for t in flat])
    R = np.array([t[2] for t in flat])
    S2 = np.array([t[3] for t in flat])
    A2 = np.array([t[4] for t in flat])
    T = np.array([t[5] for t in flat])
    Phi = D.features(S, A)
    nxt = ~T & (A2 >= 0)
    Phi2 = np.zeros_like(Phi)
    Phi2[nxt] = D.features(S2[nxt], A2[nxt])
    keep = T | nxt  # a cut-off episode's last step has no next pair
    td = (Phi - gamma * Phi2)[keep], R[keep]
    rows, ys, i = [], [], 0
    for ep in episodes:
        idx = np.arange(i, i + len(ep))
        i += len(ep)
        r = R[idx]
        G = np.array([sum(gamma ** j * r[t + j] for j in range(len(r) - t))
                      for t in range(len(r))])
        if T[idx[-1]]:
            rows.append(Phi[idx])
            ys.append(G)
        elif len(ep) > 1:
            disc = gamma ** np.arange(len(ep) - 1, 0, -1)
            rows.append(Phi[idx[:-1]] - disc[:, None] * Phi[idx[-1]])
            ys.append(G[:-1] - disc * G[-1])
    joint = np.vstack(rows), np.concatenate(ys)
    return D, Phi, td, joint, (R, S2, T)


def rvm_weights(X, y, n_basis, noise_var=None):
    m = FastRVM(max_iter=3000, fit_noise=noise_var is None, noise_var=noise_var).fit(X, y)
    w = np.zeros(n_basis)
    w[m.relevant_] = m.weights_
    return w, f'{m.relevant_.size} relevance vectors, noise sd {1 / np.sqrt(m.beta_):.2f}'


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--world', default='s1')
    ap.add_argument('--episodes', type=int, default=40)
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--states', type=int, default=1500)
    args = ap.parse_args(argv)
    gamma, nu = 0.99, 0.1
    t0 = time.perf_counter()
    episodes, kernel = record_gptd(args.world, args.seed, args.episodes)
    probe = NavigationEnv(args.world, action_mask=False)
    field, free = step_field(probe)
    P = sample_states(probe, field, free, args.states, np.random.default_rng(0), oversample=40)
    _, _, q, clear = optimal_q(probe, field, P, gamma)
    qstar, clear = q.reshape(-1, 8), clear.reshape(-1, 8)
    vstar = np.where(clear, qstar, -np.inf).max(1)
    D, Phi, td, joint, (R, S2, T) = design(episodes, kernel, nu, gamma)
    FP = np.stack([D.features(P, np.full(len(P), a)) for a in range(8)], axis=1)
    n = len(D)
    print(f'world {args.world}: {sum(map(len, episodes))} GPTD steps over {len(episodes)} '
          f'episodes ({int(T.sum())} goals), {n} dictionary pairs, {len(P)} test states')

    def report(name, fit):
        w, info = fit
        Q = np.where(clear, FP @ w, -np.inf)
        v, a = Q.max(1), Q.argmax(1)
        best = qstar[np.arange(len(P)), a] >= vstar - 0.5
        print(f'  {name:28s} corr(V, V*) {np.corrcoef(v, vstar)[0, 1]:+.2f}, V - V* '
              f'{np.mean(v - vstar):+6.1f}, greedy heading optimal {best.mean():4.0%}  ({info})',
              flush=True)

    report('TD rows, noise estimated', rvm_weights(*td, n))
    report('TD rows, noise variance 1', rvm_weights(*td, n, 1.0))
    report('joint rows, noise estimated', rvm_weights(*joint, n))
    _, _, q2, clear2 = optimal_q(probe, field, S2, gamma)
    v2 = np.where(clear2.reshape(-1, 8), q2.reshape(-1, 8), -np.inf).max(1)
    v2 = np.where(np.isfinite(v2), v2, vstar.min())  # a next state with every heading blocked
    report("oracle r + gamma V*(s')", rvm_weights(Phi, R + gamma * np.where(T, 0.0, v2), n))
    print(f'{time.perf_counter() - t0:.0f} s')
    return 0


if __name__ == '__main__':
    limit_blas_threads()
    raise SystemExit(main())
