"""R-max over a model of cell-to-cell transitions, for exploration (Brafman & Tennenholtz
2002), on the cells of the learner's tried-pairs novelty.

The state space is cut into square cells (the RVMTD option ``novelty_cell``). Every
transition observed adds to its ``(cell, action)`` pair: its count, the sum of its rewards
and the count of each next cell (or of the terminal state). The model's action values are

    ``Q(c, a) = optimistic`` for a pair not yet tried,
    ``Q(c, a) = mean r + gamma sum_c' P(c' | c, a) V(c')`` for a tried one,

with ``V(c)`` the mean, over the action masks the robot met on arriving in ``c``, of the
best value among each mask's allowed actions (the mask is part of what the robot meets in
a cell: an untried heading that a wall masks where the robot stands is no frontier
there), and every action's best for a cell never arrived in; solved by value iteration (a
``gamma``-contraction) from the last solution, when asked for after new transitions.

The optimism of every untried pair the robot can reach propagates back through the
transitions it drove to wherever it starts, where a least-squares fit of the returns
averages it with those of the episodes that did not go there. The cells alias, though:
one cell's transitions mix positions from which different headings are open.
"""

from __future__ import annotations

import itertools

import numpy as np
from rvmtd_core.kbrl import TransitionStore, kernel_matrix
from scipy import sparse
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree


def nearest_rows(W):
    """The selection matrix of the largest weight per row of ``W`` (CSR, ``(m, n)``): a
    one at the column of each nonempty row's largest entry (the nearest point under a
    Gaussian kernel; ties go to the lowest column), rows without entries empty. A kernel
    average taken through it is the nearest neighbour's value."""
    W = sparse.csr_matrix(W)
    m = W.shape[0]
    counts = np.diff(W.indptr)
    rows = np.repeat(np.arange(m), counts)
    order = np.lexsort((W.indices, -W.data, rows))
    full = np.flatnonzero(counts)
    cols = W.indices[order[W.indptr[full]]]
    return sparse.csr_matrix((np.ones(full.size), (full, cols)), shape=W.shape)


def compass_step(length, n_actions, n_dims):
    """The displacement ``(n_actions, n_dims)`` of a step of ``length`` along each of
    ``n_actions`` compass headings (action ``k`` at ``k 360 / n_actions`` degrees from the
    first state dimension towards the second), over the first two dimensions."""
    if n_dims < 2:
        raise ValueError(f'a compass step needs two position dimensions, the state has '
                         f'{n_dims}')
    angle = 2.0 * np.pi * np.arange(n_actions) / n_actions
    out = np.zeros((n_actions, n_dims))
    out[:, 0], out[:, 1] = length * np.cos(angle), length * np.sin(angle)
    return out


class _Rows:
    """A numpy array that grows by rows, doubling its capacity, so that appending is
    amortised O(1) and a view of the rows so far costs nothing."""

    def __init__(self, dtype, width=None):
        self.shape = () if width is None else (width,)
        self.data = np.zeros((16, *self.shape), dtype)
        self.n = 0

    def append(self, value):
        if self.n == len(self.data):
            self.data = np.concatenate([self.data, np.zeros_like(self.data)])
        self.data[self.n] = value
        self.n += 1
        return self.n - 1

    def view(self):
        return self.data[:self.n]


def _per_pair(untried):
    """Untried values as a scalar, per cell or per (cell, action), shaped to fill a
    ``(n_cells, n_actions)`` table."""
    return untried if np.ndim(untried) != 1 else np.reshape(untried, (-1, 1))


class CellRMax:
    """R-max values over a cell model.

    :param n_actions: number of actions. :param gamma: discount factor.
    :param optimistic: the value of an untried pair (an upper bound on the return).
    :param tol: value iteration stops when no value changes by more than this.
    :param max_iter: cap on sweeps per solve.

    The counts are kept in growing arrays, so a solve after a transition costs numpy
    operations over the model, not a Python loop over it.
    """

    TERMINAL = -1

    def __init__(self, n_actions, gamma, optimistic=0.0, tol=1e-3, max_iter=2000):
        self.n_actions, self.gamma = int(n_actions), float(gamma)
        self.optimistic, self.tol, self.max_iter = float(optimistic), float(tol), int(max_iter)
        self.cells = {}          # cell key -> index
        self.pairs = {}          # (cell index, action) -> pair index
        self.edges = {}          # (pair index, next cell index or TERMINAL) -> edge index
        self.masks = {}          # (cell index, mask as a tuple of bools) -> pattern index
        self._pair_cell, self._pair_action = _Rows(np.int64), _Rows(np.int64)
        self._count, self._reward = _Rows(np.float64), _Rows(np.float64)
        self._edge_pair, self._edge_next = _Rows(np.int64), _Rows(np.int64)
        self._edge_count = _Rows(np.float64)
        #: edges seen, and the order and keys of those that do not end the episode
        self._order = (0, np.zeros(0, np.int64), np.zeros(0, np.int64))
        self._pat_cell, self._pat_w = _Rows(np.int64), _Rows(np.float64)
        self._pat_mask = _Rows(bool, self.n_actions)
        self.V = np.zeros(0)     # the optimistic solution's cell values
        self._version = 0        # transitions added (or loaded) so far
        self._solutions = {}     # untried value -> (version, V, Q) of its last solve
        #: ``None``, or a function of the number of cells giving the value of an untried
        #: pair per cell ``(n_cells,)`` or per pair ``(n_cells, n_actions)`` in place of
        #: ``optimistic`` (at most it)
        self.bound = None

    def _cell(self, key):
        i = self.cells.get(key)
        if i is None:
            i = self.cells[key] = len(self.cells)
        return i

    def _pair(self, c, a):
        p = self.pairs.get((c, a))
        if p is None:
            p = self.pairs[(c, a)] = self._pair_cell.append(c)
            self._pair_action.append(a)
            self._count.append(0.0)
            self._reward.append(0.0)
        return p

    def _edge(self, p, j, k):
        e = self.edges.get((p, j))
        if e is None:
            e = self.edges[(p, j)] = self._edge_pair.append(p)
            self._edge_next.append(j)
            self._edge_count.append(0.0)
        self._edge_count.data[e] += k

    def _pattern(self, c, mask, k):
        key = (c, tuple(bool(v) for v in mask))
        m = self.masks.get(key)
        if m is None:
            m = self.masks[key] = self._pat_cell.append(c)
            self._pat_mask.append(key[1])
            self._pat_w.append(0.0)
        self._pat_w.data[m] += k

    def add(self, cell, a, r, next_cell, terminal, allowed_next=None):
        """One transition from ``cell`` (a hashable key) by action ``a`` with reward ``r``
        to ``next_cell``; ``allowed_next``: the action mask there (``None``: all)."""
        p = self._pair(self._cell(cell), int(a))
        self._count.data[p] += 1
        self._reward.data[p] += float(r)
        if terminal:
            j = self.TERMINAL
        else:
            j = self._cell(next_cell)
            mask = (np.ones(self.n_actions, bool) if allowed_next is None
                    else np.asarray(allowed_next, bool).reshape(self.n_actions))
            if not mask.any():
                mask = np.ones(self.n_actions, bool)
            self._pattern(j, mask, 1)
        self._edge(p, j, 1)
        self._version += 1

    def pessimistic(self):
        """A lower bound on the model's returns: the lowest mean reward of a tried pair
        (or 0, whichever is lower) forever, ``min(0, min r) / (1 - gamma)``."""
        if not self._count.n:
            return 0.0
        low = float((self._reward.view() / self._count.view()).min())
        return min(0.0, low) / (1.0 - self.gamma)

    def solve(self, untried=None):
        """The model's values ``(n_cells, n_actions)`` (see the module), from the last
        solution's ``V``; ``untried``: the value of an untried pair, default the
        optimistic bound (R-max); ``'pessimistic'``: :meth:`pessimistic`, the values of
        what was driven alone (the deployed policy's)."""
        if untried not in (None, 'pessimistic'):
            raise ValueError(f"untried: None or 'pessimistic', not {untried!r}")
        key = untried or 'optimistic'
        last = self._solutions.get(key)
        if last is not None and last[0] == self._version:
            return last[2]
        n_cells, n_pairs = len(self.cells), self._count.n
        if untried is not None:
            untried = self.pessimistic()
        elif self.bound is None:
            untried = self.optimistic
        else:
            untried = np.minimum(self.bound(n_cells), self.optimistic)
        cell_of, action_of = self._pair_cell.view(), self._pair_action.view()
        count = self._count.view()
        # each pair's expected next value, sum_j P(j | p) V(j), summed over its edges in the
        # order of their next cells (a CSR product's, without building the matrix)
        order = self._edge_order()
        to_pair, to_cell = self._edge_pair.view()[order], self._edge_next.view()[order]
        prob = self._edge_count.view()[order] / count[to_pair]

        def expected(V):
            return np.bincount(to_pair, prob * V[to_cell], minlength=n_pairs)

        mean_r = self._reward.view() / count
        # the tables are kept action by cell, so that the max over the actions runs over
        # the outer axis (numpy reduces a short inner axis many times slower)
        flat = action_of * n_cells + cell_of
        pat_cell = self._pat_cell.view()
        pat_mask = np.ascontiguousarray(self._pat_mask.view().T)
        pat_w = self._pat_w.view()
        arrived = np.bincount(pat_cell, pat_w, minlength=n_cells)
        met = arrived > 0
        Q0 = np.empty((self.n_actions, n_cells))
        Q0[:] = untried if np.ndim(untried) < 2 else untried.T
        V = np.full(n_cells, untried if np.ndim(untried) < 2 else untried.max(1))
        V0 = self.V if key == 'optimistic' else (last[1] if last is not None else V[:0])
        V[:V0.size] = V0
        for _ in range(self.max_iter):
            Q = self._backup(Q0, flat, mean_r + self.gamma * expected(V))
            best = np.where(pat_mask, Q.take(pat_cell, axis=1), -np.inf).max(0)
            V_new = Q.max(0)
            V_new[met] = (np.bincount(pat_cell, pat_w * best, minlength=n_cells)[met]
                          / arrived[met])
            done = np.abs(V_new - V).max(initial=0.0) <= self.tol
            V = V_new
            if done:
                break
        if key == 'optimistic':
            self.V = V
        Q = np.ascontiguousarray(self._backup(Q0, flat, mean_r + self.gamma * expected(V)).T)
        self._solutions[key] = (self._version, V, Q)
        return Q

    def _edge_order(self):
        """The edges that do not end the episode, sorted by pair and then next cell; kept
        between solves, the edges added since inserted."""
        n, order, keys = self._order
        total = self._edge_pair.n
        if total == n:
            return order
        new = np.arange(n, total)
        new = new[self._edge_next.view()[new] != self.TERMINAL]
        new_keys = self._edge_pair.view()[new] * (1 << 32) + self._edge_next.view()[new]
        by = np.argsort(new_keys, kind='stable')
        new, new_keys = new[by], new_keys[by]
        if new.size > 64:  # many at once (a model file): sort them all
            keys = np.concatenate([keys, new_keys])
            by = np.argsort(keys, kind='stable')
            order, keys = np.concatenate([order, new])[by], keys[by]
        else:
            at = np.searchsorted(keys, new_keys)
            order, keys = np.insert(order, at, new), np.insert(keys, at, new_keys)
        self._order = (total, order, keys)
        return order

    @staticmethod
    def _backup(Q0, flat, q):
        """The table ``Q0`` ``(n_actions, n_cells)`` (the untried pairs' values) with the
        tried pairs (flat indices ``flat``) at their values ``q``."""
        Q = Q0.copy()
        Q.reshape(-1)[flat] = q
        return Q

    def cell_values(self, untried=None):
        """The cell values ``V`` ``(n_cells,)`` of :meth:`solve`'s solution (``untried``:
        as there): per cell the best allowed pair's value, averaged over the action masks
        the robot arrived there with."""
        if not self.cells:
            return np.zeros(0)
        self.solve(untried)
        return self._solutions[untried or 'optimistic'][1]

    def tried(self):
        """Which pairs were tried: ``(n_cells, n_actions)`` booleans."""
        out = np.zeros((len(self.cells), self.n_actions), dtype=bool)
        out[self._pair_cell.view(), self._pair_action.view()] = True
        return out

    def q_values(self, keys, untried=None, unseen=None):
        """``Q`` ``(m, n_actions)`` of the cells ``keys``: the solution's (``untried``: see
        :meth:`solve`) for a cell seen; ``unseen`` (default the optimistic bound; one value,
        one per key, or one per key and action) for the actions of one never seen."""
        Q = self.solve(untried) if self.cells else np.zeros((0, self.n_actions))
        return self.rows_of(Q, keys, self.optimistic if unseen is None else unseen)

    def rows_of(self, Q, keys, unseen):
        """The rows of ``Q`` (one per cell, in the model's order) of the cells ``keys``;
        ``unseen`` (as in :meth:`q_values`) for a cell not among them."""
        out = np.full((len(keys), self.n_actions), _per_pair(unseen), dtype=float)
        for i, key in enumerate(keys):
            c = self.cells.get(key)
            if c is not None and c < len(Q):
                out[i] = Q[c]
        return out

    def __len__(self):
        return self._count.n

    def to_arrays(self, prefix):
        """The model's counts as named arrays, for a model file."""
        if not self.cells:
            return {}
        return {prefix + 'cells': np.array(list(self.cells), np.int64).reshape(len(self.cells),
                                                                              -1),
                prefix + 'pairs': np.column_stack([self._pair_cell.view(),
                                                   self._pair_action.view(),
                                                   self._count.view()]).astype(np.int64),
                prefix + 'rewards': self._reward.view().copy(),
                prefix + 'next': np.column_stack([self._edge_pair.view(),
                                                  self._edge_next.view(),
                                                  self._edge_count.view()]).astype(np.int64),
                prefix + 'masks': np.column_stack([self._pat_cell.view(),
                                                   self._pat_mask.view(),
                                                   self._pat_w.view()]).astype(np.int64),
                prefix + 'V': self.V.copy()}

    def set_arrays(self, arrays, prefix):
        """Take back what :meth:`to_arrays` wrote (an empty model when it wrote nothing),
        checked for indices and shapes that fit together."""
        self.__init__(self.n_actions, self.gamma, self.optimistic, self.tol, self.max_iter)
        if prefix + 'cells' not in arrays:
            return
        cells = np.asarray(arrays[prefix + 'cells'])
        pairs = np.asarray(arrays[prefix + 'pairs']).reshape(-1, 3)
        rewards = np.asarray(arrays[prefix + 'rewards'], float).reshape(-1)
        nxt = np.asarray(arrays[prefix + 'next']).reshape(-1, 3)
        masks = np.asarray(arrays[prefix + 'masks']).reshape(-1, self.n_actions + 2)
        n_cells, n_pairs = len(cells), len(pairs)
        if (cells.ndim != 2 or rewards.size != n_pairs
                or (n_pairs and (pairs[:, 0].min() < 0 or pairs[:, 0].max() >= n_cells
                                 or pairs[:, 1].min() < 0 or pairs[:, 1].max() >= self.n_actions
                                 or pairs[:, 2].min() < 1))
                or (len(nxt) and (nxt[:, 0].min() < 0 or nxt[:, 0].max() >= n_pairs
                                  or nxt[:, 1].min() < self.TERMINAL
                                  or nxt[:, 1].max() >= n_cells or nxt[:, 2].min() < 1))
                or (len(masks) and (masks[:, 0].min() < 0 or masks[:, 0].max() >= n_cells))):
            raise ValueError('model file: the exploration cell model has counts or indices '
                             'that do not fit together')
        self.cells = {tuple(int(v) for v in row): i for i, row in enumerate(cells)}
        for (c, a, n), r in zip(pairs.tolist(), rewards.tolist()):
            p = self._pair(c, a)
            self._count.data[p] += n
            self._reward.data[p] += r
        for p, j, k in nxt.tolist():
            self._edge(p, j, k)
        for row in masks.tolist():
            self._pattern(row[0], row[1:-1], row[-1])
        V = np.asarray(arrays.get(prefix + 'V', np.zeros(0)), float).reshape(-1)
        self.V = V[:n_cells] if V.size <= n_cells else np.zeros(0)
        self._version = int(self._count.view().sum())


class CellModel:
    """A :class:`CellRMax` over states: cells of side ``side`` per dimension, fed by
    transitions of states, read as the values the robot explores on (optimistic) or
    deploys (pessimistic, where the robot has been). The learners' ``explore_values``
    and ``greedy_values='cells'``.

    :param side: cell side per state dimension ``(d,)``.
    :param kernel: ``None``, or the width per state dimension ``(d,)`` of a Gaussian over
        every transition kept (truncated at 3 widths), through which the deployed values
        are refined: ``Q(s, a)`` is the kernel average of ``r + gamma V(s')`` over the stored
        transitions of ``a`` from about ``s``, ``V(s')`` the best such value among the
        headings allowed at ``s'``, iterated to its fixed point (kernel-based RL with a
        narrow kernel, Ormoneit & Sen 2002); a pair with less kernel mass than
        ``KERNEL_MASS`` keeps its cell's value. One cell holds positions from which
        different headings lead on; the kernel reads the steps taken from about where the
        robot stands, the cells value what the kernel has too little data for.
    :param goal_bound: bound the value of an untried pair in cell ``c`` by the fewest steps
        from ``c`` to the nearest state a terminal step was taken from: at most the
        longest step seen, each with at most the highest reward of a step seen that did not
        end the episode, ``u(c) = r_hi (1 - gamma^h) / (1 - gamma) + gamma^h optimistic``
        with ``h`` the distance from the nearest point of ``c`` over the step length (and
        never above ``optimistic``). A bound learned from the data, as A*'s straight-line
        distance: R-max then explores only where a way shorter than the known one may
        pass. Before the first terminal step, and when a step seen had a reward >= 0, the
        optimistic value everywhere. It is a bound on the true value only as far as the
        terminal states seen are the nearest ones (a landmark reached from one side).
    :param goal: ``None``, or ``(point (d,), radius)``, the goal region known beforehand
        (a terminal step ends within ``radius`` of ``point``): with ``goal_bound``, until
        the first terminal step ``h`` is the distance to the states a step of the longest
        length seen can end a terminal step from, ``|c - point| - radius - step``, so that
        R-max explores towards the goal before it has reached it (A*'s straight-line
        heuristic, not a breadth-first search); from then on the terminal states seen.
    :param reward_radius: ``None``, or a radius per state dimension ``(d,)``: an untried
        pair takes the mean reward of its action's transitions from within the radius of
        its cell's centre as what its first step will give, its value lowered by how far
        that falls below the highest reward of a step seen (``u(c, a) = u(c) + min(0,
        r_near(c, a) - r_hi)``, ``u(c)`` the value without it): a heading that ran into a
        wall a step away is not tried again, at the same cost, by every cell beside it.
    :param kernel_focus: with ``kernel``, in ``[0, 1]``: the width of the average over the
        transitions the kernel reaches, as a share of the kernel's (which still decides,
        by its mass, whether a pair has data enough): 1, the kernel's own average; below
        it each weight is raised to the power ``1 / focus^2`` (a Gaussian that much
        narrower), so the nearer transitions count more; 0, the nearest transition's
        ``r + gamma V(s')`` alone. In the fixed point and where the values are read. The
        step model is deterministic but its outcome can turn within centimetres (at a
        doorway a heading passes from a strip narrower than the kernel and stops short
        beside it): the kernel's average mixes the two outcomes, a narrower one weighs
        the steps from where the robot stands. Every focus gives an averager (weights
        that sum to 1), so the fixed point stays that of a contraction.
    :param nominal_step: ``None``, or the displacement of each action's step in state
        units ``(n_actions, d)``: where the deployed values are read at a state ``s`` of a
        cell entered, an action never tried from that cell is worth at least its step
        from ``s``: the highest reward of a step seen that did not end the episode plus
        ``gamma`` times the value of the cell ``s + step`` lies in (in a cell a step that
        ended the episode ended in, the mean reward of those steps; in a cell never
        entered, nothing more than the lower bound). Only at the read, and not in the
        values :meth:`hold` keeps (training's): the fixed point keeps untried pairs at the
        lower bound, so an idealised step does not spread through the values of the cells
        around it, and training drives what the data alone say (with the step in training
        as well, the paths came out better on some worlds and worse on others, by as much
        as the spread between seeds). The headings the sensors block are masked where the
        robot stands. So a heading never driven from a cell is not ruled out where a step
        along it is known to lead somewhere better: the robot knows what a step of its own
        does in free space, the data what the world does.
    :param goal_step: ``None``, or with ``nominal_step`` and ``goal``, a margin in state
        units: where the deployed values are read (not in :meth:`hold`'s), a heading whose
        nominal step ends at least this far inside the goal region, and whose value is
        within one step's reward of the best (the highest reward of a step seen that did
        not end the episode; 1 before one), is raised by two steps' reward, so it is taken
        before every other. Near the goal the kernel average mixes steps that ended the
        episode with steps from poses beside them that stopped just outside it, so a
        heading one step from the goal can come out a little below one that takes two.
    :param free_space: with ``goal_bound`` (two state dimensions, 8 or 4 compass actions),
        ``h`` is the length of the shortest way from the cell to the goal over a grid of
        cells of ``side`` that every heading crosses except those the robot found blocked:
        a heading masked in every action mask the robot arrived in a cell with (its sensors
        saw the step blocked) closes that cell's side towards it; cells never entered are
        open (the free-space assumption of navigation in unknown terrain, Koenig, Tovey &
        Smirnov 2003). The straight line passes through a wall the robot has already
        sensed, so with it R-max tries every cell along that wall; the way around the
        walls it knows sends it to where they may end. Never shorter than the straight
        line; the grid spans the cells entered and the goal, with a margin of
        ``FREE_SPACE_MARGIN`` cells, and is solved again once an episode (at
        :meth:`release`).
    """

    PREFIX = 'explore_cells_'
    STORE_PREFIX = 'cells_kernel_'
    #: kernel mass under which a pair keeps its cell's value: half the weight of one
    #: transition from the state itself
    KERNEL_MASS = 0.5
    #: ``free_space``: cells of open grid around the cells entered and the goal
    FREE_SPACE_MARGIN = 8

    def __init__(self, n_actions, gamma, side, optimistic=0.0, kernel=None, tol=1e-4,
                 max_sweeps=2000, goal_bound=False, goal=None, reward_radius=None,
                 kernel_focus=1.0, nominal_step=None, free_space=False, goal_step=None):
        self.side = np.asarray(side, dtype=float)
        self.rmax = CellRMax(n_actions, gamma, optimistic)
        self.free_space = bool(free_space)
        if self.free_space and (not goal_bound or self.side.size != 2
                                or n_actions not in (4, 8)):
            raise ValueError('CellModel: free_space needs goal_bound, two state dimensions '
                             f'and 4 or 8 compass actions (got goal_bound={goal_bound}, '
                             f'{self.side.size} dimensions, {n_actions} actions)')
        if goal_step is not None and (nominal_step is None or goal is None
                                      or not goal_step >= 0):
            raise ValueError('CellModel: goal_step needs nominal_step and goal, and is a '
                             f'margin >= 0 (got {goal_step!r})')
        self.goal_step = None if goal_step is None else float(goal_step)
        self._plan = None       # (key, grid origin, grid shape, distances) of free_space
        self._plan_epoch = 0    # episodes released: the grid is solved once an episode
        self.goal_bound = bool(goal_bound)
        self.goal = None if goal is None else (np.asarray(goal[0], dtype=float).reshape(-1),
                                               float(goal[1]))
        #: states a terminal step was taken from; the longest step and the highest reward
        #: of the steps seen that did not end the episode
        self._goal_from = _Rows(np.float64, self.side.size)
        #: states a terminal step ended in; the sum and the count of those steps' rewards
        self._goal_to = _Rows(np.float64, self.side.size)
        self._goal_reward = np.zeros(2)
        self._step = np.array([0.0, -np.inf])
        self._bound = None   # (goals, step, reward) -> per-cell bounds so far
        self._goal_tree = None
        self.reward_radius = None if reward_radius is None else np.broadcast_to(
            np.asarray(reward_radius, dtype=float), self.side.shape).copy()
        # per cell (in the model's order) and action, the sum and the count of the rewards
        # of the transitions from within reward_radius; for cells not yet in the model, by key
        self._near_sum = _Rows(np.float64, n_actions)
        self._near_count = _Rows(np.float64, n_actions)
        self._near_pending = {}
        if self.goal_bound or self.reward_radius is not None:
            self.rmax.bound = self._untried_values
        self.kernel = None if kernel is None else np.broadcast_to(
            np.asarray(kernel, dtype=float), self.side.shape).copy()
        self.tol, self.max_sweeps = float(tol), int(max_sweeps)
        self.store = None if kernel is None else TransitionStore(self.side.size, n_actions)
        self.kernel_focus = float(kernel_focus)
        if not 0.0 <= self.kernel_focus <= 1.0:
            raise ValueError(f'kernel_focus must be in [0, 1], got {kernel_focus!r}')
        self._kernel = None  # (version, [(tree, indices) per action], y)
        self._held = None    # (cell values, kernel solution) kept by hold()
        self.nominal_step = None if nominal_step is None else np.asarray(
            nominal_step, dtype=float).reshape(self.rmax.n_actions, self.side.size)
        self._nominal_cache = None  # (version, tables) of _nominal_tables

    def keys(self, S):
        """The cells of states ``S`` ``(m, d)``, as tuples of integers."""
        cells = np.floor(np.atleast_2d(np.asarray(S, dtype=float)) / self.side)
        return list(map(tuple, cells.astype(np.int64).tolist()))

    def add(self, s, a, r, s_next, terminal, allowed_next=None):
        (c,), (c2,) = self.keys(s), self.keys(s_next)
        self.rmax.add(c, a, r, c2, terminal, allowed_next)
        if terminal:
            self._goal_from.append(np.asarray(s, dtype=float).reshape(-1))
            self._goal_to.append(np.asarray(s_next, dtype=float).reshape(-1))
            self._goal_reward += [float(r), 1.0]
        else:
            length = float(np.linalg.norm(np.asarray(s_next, float) - np.asarray(s, float)))
            self._step = np.maximum(self._step, [length, float(r)])
        if self.reward_radius is not None:
            self._spread(np.asarray(s, dtype=float).reshape(-1), int(a), float(r))
        if self.store is not None:
            self.store.add(s, a, r, s_next, terminal, allowed_next)

    def _nominal(self, S, Q, V):
        """Raise ``Q`` ``(m, n_actions)`` read at ``S`` to ``nominal_step``'s value of
        each action never tried from the cell of its state (see ``nominal_step``); ``V``
        the cell values the read is of."""
        r_hi = self._step[1]
        rm = self.rmax
        if not np.isfinite(r_hi) or not V.size:
            return Q
        here = np.array([rm.cells.get(k, -1) for k in self.keys(S)], dtype=np.int64)
        if not (here >= 0).any():
            return Q
        tried, ends_in = self._nominal_tables()
        untried = ~tried[np.maximum(here, 0)] & (here >= 0)[:, None]
        rows, actions = np.nonzero(untried)
        if not rows.size:
            return Q
        count = self._goal_reward[1]
        r_end = self._goal_reward[0] / count if count else None
        to = self.keys(S[rows] + self.nominal_step[actions])
        for i, a, key in zip(rows, actions, to):
            if r_end is not None and key in ends_in:
                value = r_end
            else:
                j = rm.cells.get(key, -1)
                if j < 0:
                    continue
                value = r_hi + rm.gamma * V[j]
            Q[i, a] = max(Q[i, a], value)
        return Q

    def _nominal_tables(self):
        """Which (cell, action) pairs were tried, and the cells a step that ended the
        episode ended in; kept while no transition is added."""
        key = (self.rmax._version, self._goal_to.n)
        if self._nominal_cache is None or self._nominal_cache[0] != key:
            ends_in = set(self.keys(self._goal_to.view())) if self._goal_to.n else set()
            self._nominal_cache = (key, (self.rmax.tried(), ends_in))
        return self._nominal_cache[1]

    def _sync_near(self):
        """Rows of the nearby rewards for the cells the model took in since the last call."""
        n = self._near_sum.n
        for key in itertools.islice(self.rmax.cells, n, None):
            row = self._near_pending.pop(key, None)
            self._near_sum.append(0.0 if row is None else row[0])
            self._near_count.append(0.0 if row is None else row[1])

    def _spread(self, s, a, r):
        """Add reward ``r`` of action ``a`` from ``s`` to every cell whose centre is within
        ``reward_radius`` of ``s``."""
        self._sync_near()
        lo = np.floor((s - self.reward_radius) / self.side).astype(np.int64)
        hi = np.floor((s + self.reward_radius) / self.side).astype(np.int64)
        for key in itertools.product(*(range(i, j + 1) for i, j in zip(lo, hi))):
            centre = (np.asarray(key) + 0.5) * self.side
            if np.sum(((centre - s) / self.reward_radius) ** 2) >= 1.0:
                continue
            c = self.rmax.cells.get(key)
            if c is None:
                row = self._near_pending.setdefault(key, np.zeros((2, self.rmax.n_actions)))
                row[0, a] += r
                row[1, a] += 1
            else:
                self._near_sum.data[c, a] += r
                self._near_count.data[c, a] += 1

    def _set_near(self, arrays):
        """Take back the nearby rewards :meth:`to_arrays` wrote (none in a file without
        them: they gather again from the next transitions)."""
        n_actions, n_cells = self.rmax.n_actions, len(self.rmax.cells)
        self._near_sum, self._near_count = (_Rows(np.float64, n_actions),
                                            _Rows(np.float64, n_actions))
        self._near_pending = {}
        if self.reward_radius is None or self.PREFIX + 'near' not in arrays:
            return
        near = np.asarray(arrays[self.PREFIX + 'near'], float)
        keys = np.asarray(arrays.get(self.PREFIX + 'near_keys', np.zeros((0, 0))))
        keys = keys.reshape(-1, self.side.size) if keys.size else keys.reshape(0, self.side.size)
        if (near.ndim != 3 or near.shape[1:] != (2, n_actions)
                or len(near) != n_cells + len(keys) or not np.isfinite(near).all()
                or (near[:, 1] < 0).any()):
            raise ValueError(f"model file: the cell model's nearby rewards have shape "
                             f'{near.shape} for {n_cells} cells, {len(keys)} more keys and '
                             f'{n_actions} actions, or values that are not finite counts')
        for row in near[:n_cells]:
            self._near_sum.append(row[0])
            self._near_count.append(row[1])
        for key, row in zip(keys.tolist(), near[n_cells:]):
            self._near_pending[tuple(key)] = row.copy()

    def _near_penalty(self, total, count):
        """``min(0, mean nearby reward - r_hi)`` per pair (0 where nothing is near)."""
        r_hi = self._step[1]
        if not np.isfinite(r_hi):
            return np.zeros_like(total)
        return np.where(count > 0, np.minimum(total / np.maximum(count, 1) - r_hi, 0.0), 0.0)

    def _untried_values(self, n_cells):
        """The value of an untried pair in each of the model's first ``n_cells`` cells,
        per cell or per pair (``goal_bound``, ``reward_radius``)."""
        u = (np.minimum(self._cell_bounds(n_cells), self.rmax.optimistic) if self.goal_bound
             else np.full(n_cells, self.rmax.optimistic))
        if self.reward_radius is None:
            return u
        self._sync_near()
        return u[:, None] + self._near_penalty(self._near_sum.view()[:n_cells],
                                               self._near_count.view()[:n_cells])

    def explore_values(self, S):
        """R-max's values at ``S``: untried pairs and cells never entered at the bound
        (``goal_bound``: each cell's)."""
        keys = self.keys(S)
        # the bound of a cell never entered, asked for those cells only (the others read
        # the solution)
        new = [i for i, k in enumerate(keys) if k not in self.rmax.cells]
        if not new or not (self.goal_bound or self.reward_radius is not None):
            return self.rmax.q_values(keys)
        fresh = [keys[i] for i in new]
        unseen = None
        if self.goal_bound:
            unseen = np.minimum(self.untried_bound(np.array(fresh, dtype=float)),
                                self.rmax.optimistic)
        if self.reward_radius is not None:
            rows = np.array([self._near_pending.get(k, np.zeros((2, self.rmax.n_actions)))
                             for k in fresh]).reshape(len(fresh), 2, self.rmax.n_actions)
            unseen = (np.reshape(self.rmax.optimistic if unseen is None else unseen, (-1, 1))
                      + self._near_penalty(rows[:, 0], rows[:, 1]))
        full = np.full((len(keys),) + np.shape(unseen)[1:], self.rmax.optimistic)
        full[new] = unseen
        return self.rmax.q_values(keys, unseen=full)

    def untried_bound(self, cells):
        """``goal_bound``'s value of an untried pair in each of ``cells`` ``(m, d)`` (cell
        keys), ``inf`` where there is no bound yet (see ``goal_bound``)."""
        cells = np.atleast_2d(np.asarray(cells, dtype=float))
        length, r_hi = self._step
        goals = self._goal_from.view()
        if not (len(goals) or self.goal is not None) or not length > 0 or not r_hi < 0:
            return np.full(len(cells), np.inf)
        # from the cell's centre to the nearest goal state, less half the cell's diagonal
        d = self._straight_distance(cells)
        if self.free_space:
            d = np.maximum(d, self._plan_distance(cells))
        h = np.maximum(d - 0.5 * float(np.linalg.norm(self.side)), 0.0) / length
        g = self.rmax.gamma ** h
        return r_hi * (1 - g) / (1 - self.rmax.gamma) + g * self.rmax.optimistic

    def _straight_distance(self, cells):
        """From the centres of ``cells`` (keys ``(m, d)``) to the nearest state a terminal
        step was taken from; before the first, to the nearest a step of the longest length
        seen may end a terminal step from (``goal``)."""
        centres = (np.asarray(cells, dtype=float) + 0.5) * self.side
        goals = self._goal_from.view()
        if len(goals):
            if self._goal_tree is None or self._goal_tree.n != len(goals):
                self._goal_tree = cKDTree(goals)
            return self._goal_tree.query(centres, k=1)[0]
        point, radius = self.goal
        return np.maximum(np.linalg.norm(centres - point, axis=1) - radius - self._step[0],
                          0.0)

    def _plan_distance(self, cells):
        """``free_space``: the grid's way from each of ``cells`` (keys ``(m, 2)``) to the
        goal (see ``free_space``); ``0`` outside the grid (the straight line decides)."""
        _, origin, shape, dist = self._plan_field()
        idx = np.asarray(cells, dtype=np.int64).reshape(-1, 2) - origin
        inside = ((idx >= 0) & (idx < shape)).all(1)
        out = np.zeros(len(idx))
        out[inside] = dist[idx[inside, 0] * shape[1] + idx[inside, 1]]
        return out

    def _plan_field(self):
        """The free-space grid's distances to the goal, solved when the episode, the goal
        states or the step length changed since the last solve."""
        key = (self._plan_epoch, self._goal_from.n, float(self._step[0]))
        if self._plan is not None and self._plan[0] == key:
            return self._plan
        rm, n_actions = self.rmax, self.rmax.n_actions
        entered = np.array(list(rm.cells), dtype=np.int64).reshape(-1, 2)
        goals = self._goal_from.view()
        if len(goals):
            near = np.floor(goals / self.side).astype(np.int64)
        else:
            point, radius = self.goal
            reach = radius + self._step[0]
            near = np.floor(np.array([point - reach, point + reach]) / self.side).astype(
                np.int64)
        span = np.concatenate([entered, near])
        origin = span.min(0) - self.FREE_SPACE_MARGIN
        shape = span.max(0) + self.FREE_SPACE_MARGIN + 1 - origin
        nx, ny = (int(v) for v in shape)
        gx, gy = np.meshgrid(np.arange(nx), np.arange(ny), indexing='ij')
        keys = np.column_stack([gx.ravel(), gy.ravel()]) + origin
        # the grid's sources: cells near the goal, at their straight-line distance
        straight = self._straight_distance(keys)
        sources = np.flatnonzero(straight <= 1.5 * float(np.linalg.norm(self.side)))
        # a heading is closed from a cell entered when every mask met there blocked it
        open_ = np.ones((nx * ny, n_actions), dtype=bool)
        if len(entered):
            pat_cell = rm._pat_cell.view()
            seen = np.zeros((len(entered), n_actions), dtype=bool)
            met = np.zeros(len(entered), dtype=bool)
            np.logical_or.at(seen, pat_cell, rm._pat_mask.view())
            met[pat_cell] = True
            at = (entered[:, 0] - origin[0]) * ny + (entered[:, 1] - origin[1])
            open_[at[met]] = seen[met]
        angle = 2.0 * np.pi * np.arange(n_actions) / n_actions
        steps = np.rint(np.column_stack([np.cos(angle), np.sin(angle)])).astype(np.int64)
        rows, cols, weights = [], [], []
        flat = np.arange(nx * ny)
        for a, (dx, dy) in enumerate(steps):
            tx, ty = gx.ravel() + dx, gy.ravel() + dy
            ok = (tx >= 0) & (tx < nx) & (ty >= 0) & (ty < ny) & open_[:, a]
            # reversed (to -> from), so that one search from the goal gives every cell's
            # distance to it
            rows.append(tx[ok] * ny + ty[ok])
            cols.append(flat[ok])
            weights.append(np.full(ok.sum(), float(np.hypot(dx * self.side[0],
                                                            dy * self.side[1]))))
        n = nx * ny
        rows.append(np.full(sources.size, n))  # one root joined to every source
        cols.append(sources)
        weights.append(np.maximum(straight[sources], 1e-9))  # 0 would be no edge
        graph = sparse.csr_matrix((np.concatenate(weights),
                                   (np.concatenate(rows), np.concatenate(cols))),
                                  shape=(n + 1, n + 1))
        dist = dijkstra(graph, directed=True, indices=n)[:n]
        self._plan = (key, origin, np.array([nx, ny]), dist)
        return self._plan

    def _cell_bounds(self, n_cells):
        """:meth:`untried_bound` of the model's first ``n_cells`` cells, those computed
        before kept while no goal state, step length or reward changed."""
        key = (self._goal_from.n, *self._step.tolist(),
               self._plan_epoch if self.free_space else 0)
        done = self._bound[1] if self._bound is not None and self._bound[0] == key \
            else np.zeros(0)
        if done.size < n_cells:
            new = np.array(list(itertools.islice(self.rmax.cells, done.size, n_cells)),
                           dtype=float).reshape(-1, self.side.size)
            done = np.concatenate([done, self.untried_bound(new)])
            self._bound = (key, done)
        return done[:n_cells]

    def greedy_values(self, S, fallback, held=False):
        """The values of what was driven at ``S`` (untried pairs at
        :meth:`CellRMax.pessimistic`); in cells never entered ``fallback(states)``
        ``(k, n_actions)``, asked for those states only. ``held``: from the solution
        :meth:`hold` kept (made now if none is), not one with the transitions since."""
        S = np.atleast_2d(np.asarray(S, dtype=float))
        if held:
            if self._held is None:
                self.hold()
            Qc, solution = self._held
            Q = self.rmax.rows_of(Qc, self.keys(S), np.nan)
        else:
            Q = self.rmax.q_values(self.keys(S), 'pessimistic', np.nan)
            solution = self._stored_solution()
        unseen = np.isnan(Q[:, 0])
        if unseen.any():
            Q[unseen] = fallback(S[unseen])
        if solution is not None:  # none with nothing stored (at the time of a hold)
            trees, y = solution
            for a, (tree, mine) in enumerate(trees):
                if tree is None:
                    continue
                W = kernel_matrix(S / self.kernel, tree.data, 1.0, tree=tree)
                mass = np.asarray(W.sum(1)).ravel()
                near = mass >= self.KERNEL_MASS
                if near.any():
                    Q[near, a] = self._average(W[near], mass[near]) @ y[mine]
        if self.nominal_step is not None and not held:
            Q = self._nominal(S, Q, self.rmax.cell_values('pessimistic'))
            if self.goal_step is not None:
                Q = self._goal_steps(S, Q)
        return Q

    def _goal_steps(self, S, Q):
        """``goal_step``: raise, in each row of ``Q`` read at ``S``, the headings whose
        nominal step ends ``goal_step`` inside the goal region and whose value is within
        one step's reward of the row's best, by two steps' reward (so above every other,
        their order among themselves kept)."""
        point, radius = self.goal
        ends = S[:, None, :] + self.nominal_step[None, :, :]
        inside = np.linalg.norm(ends - point, axis=2) <= radius - self.goal_step
        if not inside.any():
            return Q
        r_hi = self._step[1]
        step = -r_hi if np.isfinite(r_hi) and r_hi < 0 else 1.0
        lift = inside & (Q >= Q.max(1, keepdims=True) - step)
        return np.where(lift, Q + 2.0 * step, Q)

    def hold(self):
        """Keep the deployed values' solution as it is now, for ``greedy_values(...,
        held=True)`` until the next call: a policy that acts on them for a whole episode
        solves once, not after every step."""
        Qc = (self.rmax.solve('pessimistic').copy() if self.rmax.cells
              else np.zeros((0, self.rmax.n_actions)))
        self._held = (Qc, self._stored_solution())

    def _stored_solution(self):
        """:meth:`_kernel_solution`, or ``None`` while no transition is stored."""
        return (self._kernel_solution() if self.store is not None and len(self.store)
                else None)

    def release(self):
        """Drop what :meth:`hold` kept: the next held read solves afresh (and with
        ``free_space``, the next bound's grid)."""
        self._held = None
        self._plan_epoch += 1

    def _average(self, W, mass):
        """The averaging matrix (rows summing to 1) of kernel weights ``W`` (CSR, every
        row nonempty, ``mass`` its row sums) at ``kernel_focus``."""
        if self.kernel_focus == 0.0:
            return nearest_rows(W)
        if self.kernel_focus < 1.0:  # over each row's largest first, so none underflows
            W = sparse.csr_matrix(W, copy=True)
            top = np.repeat(np.maximum.reduceat(W.data, W.indptr[:-1]), np.diff(W.indptr))
            W.data = (W.data / top) ** (1.0 / self.kernel_focus ** 2)
            mass = np.asarray(W.sum(1)).ravel()
        return sparse.diags(1.0 / mass) @ W

    def _kernel_solution(self):
        """Per action, a tree of its stored states (in kernel widths) and their indices;
        and every stored transition's ``r + gamma V(s')`` at the fixed point (see
        ``kernel``), solved after new transitions from the last solution."""
        version = self.rmax._version
        last = self._kernel
        if last is not None and last[0] == version:
            return last[1], last[2]
        S, A, R, S2, T, M = self.store.arrays()
        Qc = self.rmax.solve('pessimistic')
        nxt = np.array([self.rmax.cells.get(k, -1) for k in self.keys(S2)], dtype=np.int64)
        Q_cells = np.where((nxt >= 0)[:, None], Qc[np.maximum(nxt, 0)],
                           self.rmax.pessimistic())
        M = np.where(M.any(1, keepdims=True), M, True)
        X2 = S2 / self.kernel
        trees, rows = [], []
        for a in range(self.rmax.n_actions):
            mine = np.flatnonzero(A == a)
            if not mine.size:
                trees.append((None, mine))
                continue
            tree = cKDTree(S[mine] / self.kernel)
            trees.append((tree, mine))
            W = kernel_matrix(X2, tree.data, 1.0, tree=tree)
            mass = np.asarray(W.sum(1)).ravel()
            near = np.flatnonzero(mass >= self.KERNEL_MASS)
            W = self._average(W[near], mass[near])
            rows.append((a, near, W.tocsr(), mine))
        gamma, live = self.rmax.gamma, ~T
        # action by transition, so that the max over the actions reduces the outer axis
        Q_cells, M = np.ascontiguousarray(Q_cells.T), np.ascontiguousarray(M.T)

        def backup(y):
            Qn = Q_cells.copy()
            for a, near, W, mine in rows:
                Qn[a, near] = W @ y[mine]
            return R + gamma * np.where(live, np.where(M, Qn, -np.inf).max(0), 0.0)

        # from the cells' values one step on (and the last solution where there is one)
        y = R + gamma * np.where(live, np.where(M, Q_cells, -np.inf).max(0), 0.0)
        if last is not None and last[2].size <= y.size:
            y[:last[2].size] = last[2]
        for _ in range(self.max_sweeps):
            y_new = backup(y)
            done = np.abs(y_new - y).max(initial=0.0) <= self.tol
            y = y_new
            if done:
                break
        self._kernel = (version, trees, y)
        return trees, y

    def __len__(self):
        return len(self.rmax)

    def to_arrays(self):
        out = self.rmax.to_arrays(self.PREFIX)
        if out:
            out[self.PREFIX + 'goal_from'] = self._goal_from.view().copy()
            out[self.PREFIX + 'goal_to'] = self._goal_to.view().copy()
            out[self.PREFIX + 'goal_reward'] = self._goal_reward.copy()
            out[self.PREFIX + 'step'] = self._step.copy()
        if out and self.reward_radius is not None:
            self._sync_near()
            pending = list(self._near_pending.items())
            out[self.PREFIX + 'near_keys'] = np.array(
                [k for k, _ in pending], np.int64).reshape(len(pending), self.side.size)
            out[self.PREFIX + 'near'] = np.concatenate(
                [np.stack([self._near_sum.view(), self._near_count.view()], axis=1),
                 np.array([v for _, v in pending]).reshape(-1, 2, self.rmax.n_actions)])
        if self.store is not None and len(self.store):
            out.update(self.store.to_arrays(self.STORE_PREFIX))
        return out

    def _state_rows(self, values):
        """Growing rows of the states ``values`` (flat, ``d`` values a state)."""
        rows = _Rows(np.float64, self.side.size)
        for g in np.reshape(values, (-1, self.side.size)):
            rows.append(g)
        return rows

    def set_arrays(self, arrays):
        """Take back :meth:`to_arrays`'s counts (and with ``kernel``, the transitions;
        a file written without them deploys on the cells alone until new ones come)."""
        self.rmax.set_arrays(arrays, self.PREFIX)
        if self.goal_bound or self.reward_radius is not None:
            self.rmax.bound = self._untried_values
        self._set_near(arrays)
        self._kernel = self._held = self._nominal_cache = None
        self._goal_from = self._state_rows(np.zeros(0))
        self._step, self._bound, self._goal_tree = np.array([0.0, -np.inf]), None, None
        self._plan = None
        # a file written before the ending states were kept has none: a nominal step
        # into the goal is then valued at the lower bound until the next goal
        goal_to = np.asarray(arrays.get(self.PREFIX + 'goal_to', np.zeros(0)), float)
        goal_reward = np.asarray(arrays.get(self.PREFIX + 'goal_reward', np.zeros(2)),
                                 float).reshape(-1)
        if (goal_to.size % self.side.size or not np.isfinite(goal_to).all()
                or goal_reward.size != 2 or not np.isfinite(goal_reward).all()
                or goal_reward[1] < 0):
            raise ValueError("model file: the cell model's goal ends are malformed (ending "
                             f'states of {goal_to.size} values for {self.side.size} '
                             f'dimensions, reward sum and count {goal_reward.tolist()})')
        self._goal_to = self._state_rows(goal_to)
        self._goal_reward = goal_reward
        if self.PREFIX + 'step' in arrays:
            goals = np.asarray(arrays.get(self.PREFIX + 'goal_from', np.zeros(0)), float)
            step = np.asarray(arrays[self.PREFIX + 'step'], float).reshape(-1)
            if (goals.size % self.side.size or step.size != 2
                    or not np.isfinite(goals).all() or np.isnan(step).any()):
                raise ValueError("model file: the cell model's goal states or step "
                                 f'bounds are malformed (goal states of {goals.size} values '
                                 f'for {self.side.size} dimensions, {step.size} step bounds)')
            self._goal_from = self._state_rows(goals)
            self._step = step
        if self.store is not None:
            self.store = TransitionStore(self.side.size, self.rmax.n_actions)
            if self.STORE_PREFIX + 'A' in arrays:
                self.store.set_arrays(arrays, self.STORE_PREFIX)
                if len(self.store) != self.rmax._version:
                    raise ValueError(
                        f'model file: the cell model holds {len(self.store)} transitions '
                        f'for {self.rmax._version} counted ones (they are kept together)')
