"""The navigation agent and its compass stepper, without ROS: what the learner node wires
to topics and the headless environment runs against the simulator core."""

import numpy as np
import pytest
from rvmtd_core.control import EpsilonSchedule
from rvmtd_core.kernels import GaussianKernel, StateActionKernel, compass_action_kernel
from rvmtd_core.presets import make_learner
from rvmtd_ros.agent import CompassStepper, NavigationAgent
from rvmtd_ros.nav_env import NavigationEnv
from rvmtd_ros.task import NavigationTask
from stub_learners import LearnsNothing

TASK = NavigationTask((12.0, 2.0), 1.0, max_steps=3)


def _learner(method='rvmtd'):
    kernel = StateActionKernel(GaussianKernel([1.0, 1.0]), compass_action_kernel())
    return make_learner(method, kernel, 0.1, 0.99, optimistic_value=0.0, refit_every=1,
                        targets='joint')


def test_only_sonar_fired_since_the_previous_observation_is_fresh():
    st = CompassStepper(TASK)
    st.record_sonar(3, 1.0, 0.1)  # 10 degrees: dead ahead
    r, a = st.fresh_sonar(1.0)
    assert list(r) == [pytest.approx(0.1)] and np.degrees(a[0]) == pytest.approx(10.0)
    st.record_sonar(4, 1.1, 2.0)
    r, a = st.fresh_sonar(1.1)  # sonar_3 fired before the previous observation: stale
    assert list(r) == [pytest.approx(2.0)] and np.degrees(a[0]) == pytest.approx(-10.0)
    assert st.fresh_sonar(1.2)[0].size == 0  # nothing fired since
    st.record_sonar(5, 0.1, 1.5)  # a restarted simulator: its clock starts again
    assert list(st.fresh_sonar(0.1)[0]) == [pytest.approx(1.5)]
    st.record_sonar(99, 0.2, 1.0)  # outside the ring: ignored
    assert st.fresh_sonar(0.2)[0].size == 0


def test_the_stepper_masks_what_the_headless_environment_masks():
    """From the same laser scan and sonar ring at the same pose, the stepper's mask is the
    environment's; stale sonar is left out, and action_mask=False gives none."""
    env = NavigationEnv('s1', sonar_per_period=16)
    pose = (8.4, 8.5, 3.4)  # 0.55 m west of the interior wall, facing away from it
    env.reset(options={'pose': pose})
    expected = env.allowed_headings()
    assert not expected[0] and expected[4]  # east blocked, west clear
    w = env.world
    st = CompassStepper(env.task)
    t = 5.0
    for i, r in enumerate(w.sonar()):
        st.record_sonar(i, t, float(r))
    laser = w.laser()
    got = st.mask(tuple(w.pose), t, laser, w.laser_spec.angles)
    assert got.dtype == np.int8 and list(got) == list(expected)
    # a second later the pings are out of the sonar window; the laser, facing west, does
    # not see the wall behind: east is no longer masked
    later = st.mask(tuple(w.pose), t + 1.0, laser, w.laser_spec.angles)
    assert later[0] and later[4]
    off = CompassStepper(env.task, action_mask=False)
    assert off.mask(tuple(w.pose), t, laser, w.laser_spec.angles) is None


class _Recorder:
    """Wraps a learner, logging the calls the agent makes."""

    def __init__(self, learner, log):
        self._l, self.log = learner, log

    def __getattr__(self, name):
        attr = getattr(self._l, name)
        if name in ('update', 'begin_episode', 'end_episode'):
            def logged(*a, **k):
                self.log.append(name)
                return attr(*a, **k)
            return logged
        return attr


def _drive(agent, log, x0=3.0, t0=1.0, periods=2000):
    """Feed the agent a robot that follows its commands exactly (kinematics, no walls)."""
    x, y, th = x0, 4.6, 0.0
    laser, angles = np.full(181, np.inf), np.linspace(-np.pi / 2, np.pi / 2, 181)
    t, ends = t0, []
    for _ in range(periods):
        cmd = agent.observe((x, y, th), t, laser, angles)
        log.append('cmd' if cmd is not None else 'stop')
        ended = agent.learn()
        if ended is not None:
            ends.append(ended)
            break
        v, w = cmd
        th += 0.1 * w
        x, y = x + 0.1 * v * np.cos(th), y + 0.1 * v * np.sin(th)
        t += 0.1
    return ends


def test_the_agent_commands_the_next_step_before_the_update_and_ends_the_episode():
    log = []
    learner = _Recorder(_learner(), log)
    agent = NavigationAgent(learner, CompassStepper(TASK), EpsilonSchedule(0.0, 0.9, 0.0),
                            np.random.default_rng(0))
    ends = _drive(agent, log)
    assert log[:2] == ['begin_episode', 'cmd']
    updates = [i for i, e in enumerate(log) if e == 'update']
    assert len(updates) == 3  # max_steps
    for i in updates[:-1]:  # within the episode: the next step's command, then the update
        assert log[i - 1] == 'cmd'
    assert log[-3:] == ['stop', 'update', 'end_episode']
    (end,) = ends
    assert (end.episode, end.steps, end.outcome) == (1, 3, 'timeout')
    assert end.ret == -3.0 and agent.episode == 1 and not agent.in_episode
    assert learner.episodes_ == 1


def test_an_evaluating_agent_does_not_learn_and_a_resumed_one_counts_on():
    log = []
    learner = _Recorder(_learner('gptd'), log)
    agent = NavigationAgent(learner, CompassStepper(TASK), EpsilonSchedule(1.0, 1.0, 1.0),
                            np.random.default_rng(0), learn=False, episode=7)
    (end,) = _drive(agent, log)
    assert end.episode == 8 and end.steps == 3
    assert not {'update', 'begin_episode', 'end_episode'} & set(log)
    assert learner.episodes_ == 0


class _Swing:
    """East, except one step east of x = 3.25, where west beats east by a hair; second
    best everywhere: north-east."""

    n_actions, gamma = 8, 0.99

    def q_values(self, s, explore=True):
        q = np.zeros(8)
        q[0], q[1] = 1.0, 0.5
        if abs(s[0] - 3.75) < 0.2:
            q[4] = 1.01
        return q


class _SwingLearner(LearnsNothing, _Swing):
    """:class:`_Swing` as a learner that learns nothing."""


@pytest.mark.parametrize('learn, loop_cell, train_guard, headings', [
    (False, 0.0, False, [0, 4, 0]),     # deploying, no guard: the swing
    (False, 0.5, False, [0, 4, 1]),     # deploying through the guard
    (True, 0.5, False, [0, 4, 0]),      # training: the guard only when asked
    (True, 0.5, True, [0, 4, 1])])
def test_an_agent_acts_through_the_loop_guard_deploying_and_when_asked_training(
        learn, loop_cell, train_guard, headings):
    stepper = CompassStepper(TASK)
    chosen = []
    start = stepper.start
    stepper.start = lambda a, pose, t: (chosen.append(a), start(a, pose, t))[1]
    agent = NavigationAgent(_SwingLearner(), stepper, EpsilonSchedule(0.0, 0.9, 0.0),
                            np.random.default_rng(0), learn=learn, loop_cell=loop_cell,
                            train_loop_guard=train_guard)
    (end,) = _drive(agent, [], x0=3.25)
    assert end.steps == 3 and chosen == headings
