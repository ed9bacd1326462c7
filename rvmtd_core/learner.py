"""What every value learner of the core shares: the interface the control loop drives."""

from __future__ import annotations

import numpy as np
from rvmtd_core._validation import check_reward, check_state, check_unit_interval
from rvmtd_core.config import replace


class Learner:
    """Base class of the on-policy control learners (RVMTD, GPTD).

    The control loop calls, per episode: :meth:`begin_episode`; then for each transition
    :meth:`update` with ``(s, a, r, s_next, a_next, terminal)`` (``a_next`` is ``None`` when
    the episode ends there; ``allowed_next``, optional, is the action mask of ``s_next``
    for learners that bootstrap from a maximum over actions); then :meth:`end_episode`.
    :meth:`q_values` gives the action values used to act.

    :param kernel: a :class:`~rvmtd_core.kernels.StateActionKernel`.
    :param gamma: discount factor in [0, 1].
    """

    method = 'base'
    #: the attribute that holds the episode in progress (:meth:`swap_episode`)
    _episode_attr = '_episode'

    def __init__(self, kernel, gamma):
        self.kernel = kernel
        self.gamma = check_unit_interval('gamma', gamma)
        self.episodes_ = 0

    @property
    def n_actions(self):
        return self.kernel.n_actions

    @property
    def n_dims(self):
        return self.kernel.n_dims

    def q_values(self, s, explore=True):
        """Estimated ``Q(s, a)`` for every action, shape ``(n_actions,)``.

        :param explore: include any exploration bonus the learner uses while learning;
            ``False`` gives the estimate a greedy evaluation acts on.
        """
        raise NotImplementedError

    def begin_episode(self):
        raise NotImplementedError

    def update(self, s, a, r, s_next, a_next, terminal, allowed_next=None):
        raise NotImplementedError

    def end_episode(self):
        raise NotImplementedError

    def swap_episode(self, state):
        """Make ``state`` the episode in progress (``None``: none) and return the one it
        replaces, so that several episodes, one per robot, go on at once on one model, each
        kept aside while another updates (:class:`SharedLearner`). What an episode keeps is
        its own; the dictionary and the model are shared, and an episode's record follows
        the dictionary's growth by the others (see the learners' ``update``)."""
        old = getattr(self, self._episode_attr, None)
        setattr(self, self._episode_attr, state)
        return old

    @property
    def dictionary_size(self):
        return len(self.dictionary)

    @property
    def relevance_vectors(self):
        """Number of relevance vectors, or ``None`` for a learner without them."""
        return None

    def _check_transition(self, s, a, r, s_next, a_next):
        s = check_state('state', s, self.n_dims)
        s_next = check_state('next state', s_next, self.n_dims)
        r = check_reward(r)
        a = self._check_action('action', a)
        if a_next is not None:
            a_next = self._check_action('next action', a_next)
        return s, a, r, s_next, a_next

    def _check_action(self, name, a):
        if isinstance(a, (bool, np.bool_)) or int(a) != a or not 0 <= int(a) < self.n_actions:
            raise ValueError(f'{name} must be an integer in 0..{self.n_actions - 1}, got {a!r}')
        return int(a)

    # persistence hooks: flat dicts of arrays plus JSON-able config
    def get_config(self):
        raise NotImplementedError

    def get_arrays(self):
        raise NotImplementedError

    def set_arrays(self, arrays):
        raise NotImplementedError


def build_config(cls, config, options):
    """A learner's configuration: ``config`` (default ``cls()``) with the fields
    ``options`` changed; a field it does not have is refused by name."""
    if config is None:
        config = cls()
    elif not isinstance(config, cls):
        raise TypeError(f'config must be a {cls.__name__}, got {config!r}; give options by '
                        f'name, e.g. nu=0.1')
    return replace(config, **options) if options else config


def finite(v):
    """Configuration check: a finite number."""
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
    return None if ok else 'must be a finite number'


def coerce_floats(config, names):
    """Store the integers given for the float fields ``names`` of a frozen configuration
    as floats, so that a configuration reads the same however its numbers were written."""
    for name in names:
        v = getattr(config, name)
        if isinstance(v, int) and not isinstance(v, bool):
            object.__setattr__(config, name, float(v))


class SharedLearner:
    """One learner that several robots feed at once, each its own episodes: one
    :meth:`view` per robot, which is what that robot's control loop drives as its learner.

    Every transition of every robot updates the one model (dictionary, weights, fit); each
    robot's episode in progress is swapped in for its own calls (:meth:`Learner.swap_episode`)
    and kept aside otherwise. With one robot it is the learner itself, call for call.

    :param learner: a :class:`Learner`.
    """

    def __init__(self, learner):
        self.learner = learner
        self._views = 0

    def view(self):
        """A new robot's view of the learner (:class:`EpisodeView`); create them all before
        the first episode (a second one puts a learner that needs it, GPTD, into its mode of
        concurrent episodes)."""
        self._views += 1
        if self._views == 2 and hasattr(self.learner, 'concurrent_episodes'):
            self.learner.concurrent_episodes()
        return EpisodeView(self.learner)


class EpisodeView:
    """A learner as one robot of a :class:`SharedLearner` sees it: settings are the shared
    learner's; ``begin_episode``, ``update``, ``end_episode``, ``abort_episode`` and the
    values the robot acts on (``q_values``, ``q_values_batch``) are this robot's episode's
    (the shared model's, or for GPTD its episode's private copy)."""

    def __init__(self, learner):
        self._learner = learner
        self._state = None  # this robot's episode while another one's is in

    def __getattr__(self, name):
        return getattr(self._learner, name)

    def _run(self, fn, *args, **kwargs):
        other = self._learner.swap_episode(self._state)
        try:
            return fn(*args, **kwargs)
        finally:
            self._state = self._learner.swap_episode(other)

    def begin_episode(self):
        return self._run(self._learner.begin_episode)

    def update(self, *args, **kwargs):
        return self._run(self._learner.update, *args, **kwargs)

    def end_episode(self):
        return self._run(self._learner.end_episode)

    def q_values(self, *args, **kwargs):
        return self._run(self._learner.q_values, *args, **kwargs)

    def q_values_batch(self, *args, **kwargs):
        return self._run(self._learner.q_values_batch, *args, **kwargs)

    def abort_episode(self):
        abort = getattr(self._learner, 'abort_episode', None)
        if abort is not None:
            self._run(abort)
        self._state = None
