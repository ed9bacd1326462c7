"""The step-model optimum (rvmtd_ros.optimum) against the controller and sensors it models."""

import math
import warnings

import numpy as np
import pytest
from rvmtd_ros.nav_env import NavigationEnv
from rvmtd_ros.optimum import (
    Optimum,
    StepModel,
    StepSettings,
    heading_hits,
    optimum_for,
    simulate_step,
    value_iteration,
)
from rvmtd_ros.task import ControllerConfig, action_mask, blocked_headings, sensor_points


@pytest.mark.parametrize('cfg', [ControllerConfig(),
                                 ControllerConfig(mask_margin=0.0, mask_extra_angle=0.0)])
def test_heading_hits_are_blocked_headings_point_by_point(cfg):
    rng = np.random.default_rng(0)
    for _ in range(50):
        P = rng.uniform(-1.5, 1.5, size=(rng.integers(1, 6), 2))
        yaw = rng.uniform(-math.pi, math.pi)
        assert np.array_equal(heading_hits(P, yaw, cfg).any(axis=0),
                              blocked_headings(P, yaw, cfg))


def test_a_free_step_is_the_controllers_own_motion():
    # a straight step covers the controller's 0.5 m less its 1 cm tolerance, at most
    m = simulate_step(0, 0)
    assert 0.49 <= m.checks[-1][0] <= 0.5 and abs(m.checks[-1][1]) < 1e-6
    # a turn first: the drive starts later, and the end lies along the new heading
    m2 = simulate_step(0, 2)
    assert m2.periods[0] > m.periods[0]
    assert abs(m2.checks[-1][0]) < 1e-3 and 0.49 <= m2.checks[-1][1] <= 0.5


def _corridor_env(tmp_path):
    """A 6 x 3 m room with the landmark at its east end."""
    occ = np.zeros((60, 120), dtype=bool)
    occ[:2], occ[-2:], occ[:, :2], occ[:, -2:] = True, True, True, True
    occ[28:32, 108:112] = True  # landmark box at (5.5, 1.5)
    grey = np.where(occ, 0, 254).astype(np.uint8)[::-1]
    (tmp_path / 'c.pgm').write_bytes(b'P5\n120 60\n255\n' + grey.tobytes())
    (tmp_path / 'c.yaml').write_text('image: c.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n')
    (tmp_path / 'c_task.yaml').write_text('map: c.yaml\nlandmark: [5.5, 1.5]\n'
                                          'landmark_size: [0.2, 0.2]\ngoal_radius: 1.0\n'
                                          'start_region: [0.5, 0.5, 5.5, 2.5]\n')
    return NavigationEnv(str(tmp_path / 'c_task.yaml'))


def test_open_corridor_optimum_is_the_straight_line(tmp_path):
    env = _corridor_env(tmp_path)
    opt = optimum_for(env, cache_dir=str(tmp_path / 'cache'))
    step = np.hypot(*simulate_step(0, 0).checks[-1])
    for x in (1.0, 1.6, 2.3, 3.0):
        # facing east, along the corridor's middle: ceil((4.5 - x) / step) steps
        assert opt.steps((x, 1.5, 0.0), 0) == math.ceil((4.5 - x) / step - 1e-9)
        assert opt.rollout((x, 1.5, 0.0), 0) == math.ceil((4.5 - x) / step - 1e-9)
    # a second call reads the cache
    again = optimum_for(env, cache_dir=str(tmp_path / 'cache'))
    assert np.array_equal(again.V, opt.V)
    # Q* of heading east from 3 m: one step, then the rest
    q = opt.q_values((3.0, 1.5, 0.0), 0)
    assert int(np.argmax(q)) in (0, 1, 7)
    assert q[0] == pytest.approx(-(1 - 0.99 ** 4) / 0.01, abs=1e-3)


@pytest.fixture(scope='module')
def s1_model():
    env = NavigationEnv('s1')
    return env, StepModel(env.occ_map, StepSettings.of_env(env))


def test_lattice_mask_is_the_action_mask_at_cell_centres(s1_model):
    env, m = s1_model
    w = env.world
    rng = np.random.default_rng(2)
    free = np.argwhere(w.clear > 0.45)
    bearings = np.radians(w.sonar_spec.bearings_deg)
    same = 0
    for _ in range(60):
        r, c = free[rng.integers(len(free))]
        j = int(rng.integers(8))
        x, y = env.occ_map.cell_to_world(r, c)
        w.reset(pose=(float(x), float(y), j * math.pi / 4))
        pts = sensor_points(w.laser(), w.laser_spec.angles, w.sonar(), bearings)
        real = action_mask(pts, w.pose, env.task, env.controller.cfg).astype(bool)
        same += np.array_equal(real, m.allowed[j, :, r, c])
    assert same >= 58  # exact but for rays grazing a cell corner in float32


def test_transitions_agree_with_the_continuous_step(s1_model):
    env, m = s1_model
    opt = Optimum(m, np.zeros(m.n_states, np.float32), np.zeros(m.n_states, np.int16))
    nxt, kind = m.transitions()
    rng = np.random.default_rng(3)
    agree = 0
    for _ in range(200):
        st = (int(rng.integers(m.n_phase)), int(rng.integers(8)), int(rng.integers(m.NY)),
              int(rng.integers(m.NX)))
        k = int(rng.integers(8))
        i = int(m.state_index(*st))
        (nx_state, kd) = opt.step(st, k)
        agree += (int(m.state_index(*nx_state)) == nxt[k, i]) and kd == kind[k, i]
    # the table reads each lattice point's map cell from that cell's centre
    assert agree >= 180


def test_value_iteration_on_a_chain_with_a_shortcut_through_a_collision():
    # states 0..4 in a row, goal after 4; action 0 steps right, action 1 from state 0 jumps
    # to state 3 with a collision: -100 is worse than two more steps
    n = 5
    nxt = np.array([[1, 2, 3, 4, 4], [3, 1, 2, 3, 4]], dtype=np.int32)
    kind = np.array([[0, 0, 0, 0, 2], [1, 1, 1, 1, 2]], dtype=np.int8)
    nxt8 = np.repeat(nxt[:1], 8, axis=0)
    kind8 = np.repeat(kind[:1], 8, axis=0)
    nxt8[1], kind8[1] = nxt[1], kind[1]
    s = StepSettings((0, 0), 1.0, 100, -1.0, -100.0, 0.99, {}, {}, {}, {}, 0.1, 0.01, 4)
    V, steps, policy, _ = value_iteration(nxt8, kind8, np.ones((8, n), dtype=bool), s)
    assert list(steps) == [5, 4, 3, 2, 1]
    assert V[0] == pytest.approx(-(1 - 0.99 ** 5) / 0.01, abs=1e-4)
    assert policy[0] != 1


def test_fewer_reachable_starts_than_asked_for_are_reported(tmp_path):
    from rvmtd_ros.evaluate import evaluation_starts
    env = _corridor_env(tmp_path)
    opt = optimum_for(env, cache_dir=str(tmp_path / 'cache'))
    with pytest.warns(RuntimeWarning, match=r'world c_task: (\d+) evaluation starts, not the '
                                            r'500 asked for: \1 of its \d+ start cells reach '
                                            r'the goal within 100 compass steps'):
        starts = evaluation_starts(env, 500, optimum=opt)
    assert 0 < len(starts) < 500
    with warnings.catch_warnings():
        warnings.simplefilter('error')  # as many as asked for: no warning
        assert len(evaluation_starts(env, 3, optimum=opt)) == 3
