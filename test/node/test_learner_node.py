import csv
import json

import numpy as np
import pytest
from geometry_msgs.msg import Twist
from rclpy.parameter import Parameter
from rvmtd_core.persistence import load_model
from rvmtd_ros.learner_node import LearnerNode
from sim_bridge.simulator_node import SimulatorNode
from std_msgs.msg import String
from visualization_msgs.msg import MarkerArray


def _node(cls, ros, **params):
    return ros.add(cls(context=ros.ctx,
                       parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]))

def _pose_at(sec, x=3.0, y=4.6):
    """Ground truth at ``(x, y)`` facing east, stamped ``sec``."""
    from nav_msgs.msg import Odometry

    o = Odometry()
    o.header.stamp.sec = sec
    o.pose.pose.position.x, o.pose.pose.position.y = x, y
    o.pose.pose.orientation.w = 1.0
    return o


def _scan_at(sec, ranges, range_min=0.02, range_max=8.0):
    """A 181-beam scan over 180 degrees stamped ``sec``."""
    from sensor_msgs.msg import LaserScan

    s = LaserScan()
    s.header.stamp.sec = sec
    s.angle_min, s.angle_increment = -1.57, 3.14 / 180
    s.range_min, s.range_max = range_min, range_max
    s.ranges = ranges
    return s



def test_lockstep_episodes_end_reset_publish_stats_and_resume(ros, tmp_path):
    model, results = str(tmp_path / 'model.npz'), str(tmp_path / 'results.csv')
    sim = _node(SimulatorNode, ros, lockstep=True, seed=1)
    learner = _node(LearnerNode, ros, episodes=3, max_steps=4, model_path=model,
                    results_path=results, seed=2)
    stats = ros.collect(String, 'episode_stats', 100)
    cmds = ros.collect(Twist, 'cmd_vel')
    markers = ros.collect(MarkerArray, 'learner_markers')
    assert ros.spin_until(lambda: learner.finished, 120)
    assert ros.spin_until(lambda: len(stats) >= 3, 5)
    got = [json.loads(m.data) for m in stats]
    assert [g['episode'] for g in got] == [1, 2, 3]
    assert all(1 <= g['steps'] <= 4 for g in got)
    assert all(g['outcome'] in ('goal', 'timeout') for g in got)
    assert all(g['dictionary_size'] >= 1 for g in got)
    assert len(cmds) > 10
    assert ros.spin_until(lambda: len(markers) >= 3, 5)  # one per episode
    dic, pol = markers[-1].markers
    assert dic.ns == 'dictionary' and len(dic.points) == learner.learner.dictionary_size
    assert pol.ns == 'greedy_policy' and len(pol.points) == 2 * 15 * 10  # 1 m grid over S1
    assert dic.header.frame_id == 'map'
    with open(results) as f:
        rows = list(csv.DictReader(f))
    assert [int(r['episode']) for r in rows] == [1, 2, 3]
    assert rows[0]['method'] == 'rvmtd' and rows[0]['env'] == 'nav-s1'
    saved, extra = load_model(model)
    assert extra['episode'] == 3 and saved.episodes_ == 3
    # a new learner on the same model file resumes the count and the model
    learner2 = _node(LearnerNode, ros, episodes=4, max_steps=4, model_path=model,
                     results_path=results, seed=2)
    assert learner2.episode == 3
    assert learner2.learner.dictionary_size == saved.dictionary_size
    assert ros.spin_until(lambda: learner2.finished, 60)
    with open(results) as f:
        assert [int(r['episode']) for r in csv.DictReader(f)] == [1, 2, 3, 4]
    assert sim.world.time > 1.0


def test_learner_against_a_free_running_simulator(ros, tmp_path):
    """Real time: the simulator runs on by its clock and the learner acts on each scan."""
    sim = _node(SimulatorNode, ros, lockstep=False, real_time_factor=5.0, seed=3)
    learner = _node(LearnerNode, ros, episodes=2, max_steps=3, seed=4,
                    results_path=str(tmp_path / 'results.csv'))
    stats = ros.collect(String, 'episode_stats', 10)
    assert ros.spin_until(lambda: learner.finished, 120)
    assert ros.spin_until(lambda: len(stats) >= 2, 5)
    got = [json.loads(m.data) for m in stats]
    assert [g['episode'] for g in got] == [1, 2]
    assert all(1 <= g['steps'] <= 3 for g in got)
    assert sim.world.time > 1.0


@pytest.mark.parametrize('params, name', [
    (dict(method='sarsa'), 'method'), (dict(nu=0.0), 'nu'), (dict(gamma=1.5), 'gamma'),
    (dict(episodes=0), 'episodes'), (dict(world='/none.yaml'), 'world'),
    (dict(mode='evaluate', model_path='/tmp/does-not-exist.npz'), 'model_path'),
    (dict(epsilon=1.5), 'epsilon'), (dict(action_kernel=[1.0, 0.6]), 'action_kernel'),
    (dict(action_kernel=[1.0, 1.0, 1.0, 1.0, -1.0]), 'action_kernel'),
    (dict(targets='td'), 'targets'), (dict(max_steps=0), 'max_steps'),
    (dict(mask_sonar_window=-1.0), 'mask_sonar_window'),
    (dict(state_source='imu'), 'state_source'), (dict(sigma=-1.0), 'sigma'),
    (dict(targets='paper'), 'targets'), (dict(forget=0.0), 'forget'),
    (dict(loop_cell=-0.5), 'loop_cell'),
])
def test_invalid_learner_parameters_name_the_parameter(ros, params, name):
    with pytest.raises(ValueError, match=name):
        _node(LearnerNode, ros, **params)


def test_an_evaluating_node_deploys_through_the_loop_guard(ros, tmp_path):
    from rvmtd_core.kernels import GaussianKernel, StateActionKernel, compass_action_kernel
    from rvmtd_core.persistence import save_model
    from rvmtd_core.presets import make_learner
    from rvmtd_ros.task import NavigationConfig

    path = str(tmp_path / 'model.npz')
    kernel = StateActionKernel(GaussianKernel([1.0, 1.0]), compass_action_kernel())
    save_model(path, make_learner('gptd', kernel, 0.1))
    node = _node(LearnerNode, ros, mode='evaluate', model_path=path)
    assert not node.agent.learn_enabled
    assert node.agent.loop_cell == NavigationConfig.loop_cell > 0
    assert _node(LearnerNode, ros, mode='evaluate', model_path=path,
                 loop_cell=0.0).agent.loop_cell == 0.0


@pytest.mark.parametrize('method, eps', [('rvmtd', 0.0), ('gptd', 0.1)])
def test_exploration_defaults_match_the_headless_experiment(ros, method, eps):
    learner = _node(LearnerNode, ros, method=method)
    assert learner.schedule(0) == pytest.approx(eps)
    learner = _node(LearnerNode, ros, method=method, epsilon=0.3)
    assert learner.schedule(0) == pytest.approx(0.3)


def test_the_default_learner_is_the_headless_navigation_tasks(ros):
    """With no parameters the node builds the learner rvmtd-experiment --env nav-s1 trains,
    for each method; a parameter changes its option."""
    from rvmtd_core import experiment as core
    from rvmtd_core.kernels import GaussianKernel, StateActionKernel
    from rvmtd_ros.experiment import get_preset

    preset = get_preset('nav-s1')
    for method in ('rvmtd', 'rvmtd-paper', 'gptd'):
        kernel = StateActionKernel(GaussianKernel(preset.state_variances),
                                   preset.action_kernel(None))
        headless = core.make_learner(method, kernel, preset.nu,
                                     **core.preset_learner_opts(preset))
        node = _node(LearnerNode, ros, method=method).learner
        assert node.config == headless.config
        assert np.array_equal(node.kernel.action_kernel.table,
                              headless.kernel.action_kernel.table)
    assert _node(LearnerNode, ros).learner.config.targets == 'joint'
    # the goal region bounds exploration from the start: the task's, or the parameters'
    assert _node(LearnerNode, ros).learner.config.explore_goal == (13.0, 4.7, 1.0)
    assert _node(LearnerNode, ros, goal_x=2.0, goal_y=3.0, goal_radius=0.5
                 ).learner.config.explore_goal == (2.0, 3.0, 0.5)
    assert _node(LearnerNode, ros, explore_goal_known=False).learner.config.explore_goal is None
    assert _node(LearnerNode, ros, targets='lambda').learner.config.targets == 'lambda'
    assert _node(LearnerNode, ros, method='gptd', sigma=0.5).learner.config.sigma == 0.5


def test_the_action_kernel_is_a_parameter(ros):
    table = _node(LearnerNode, ros).learner.kernel.action_kernel.table
    np.testing.assert_allclose(table[0, :5], [1.0, 0.6, 0.3, 0.0, 0.0])  # the paper's
    table = _node(LearnerNode, ros, action_kernel=[1.0, 0.5, 0.1, 0.0, 0.0],
                  method='gptd').learner.kernel.action_kernel.table
    np.testing.assert_allclose(table[2], [0.1, 0.5, 1.0, 0.5, 0.1, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(table, table.T)


def test_a_corrupt_model_file_is_refused_and_left_alone(ros, tmp_path):
    bad = tmp_path / 'model.npz'
    bad.write_bytes(b'PK\x03\x04 truncated')
    with pytest.raises(ValueError, match='model_path'):
        _node(LearnerNode, ros, model_path=str(bad))
    assert bad.read_bytes() == b'PK\x03\x04 truncated'


def test_nan_and_inf_scans_do_not_crash_the_learner(ros):
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import LaserScan

    learner = _node(LearnerNode, ros, reset_service='')
    scan_pub = ros.probe.create_publisher(LaserScan, 'scan', 10)
    odom_pub = ros.probe.create_publisher(Odometry, 'ground_truth', 10)
    cmds = ros.collect(Twist, 'cmd_vel')
    assert ros.spin_until(lambda: scan_pub.get_subscription_count() > 0)
    for k in range(30):
        odom_pub.publish(_pose_at(k + 1))
        scan_pub.publish(_scan_at(k + 1, [float('nan'), float('inf'), float('-inf')] * 60
                                  + [float('nan')], range_min=0.0, range_max=0.0))
        ros.spin_for(0.02)
    assert ros.spin_until(lambda: len(cmds) > 5)
    assert all(np.isfinite([c.linear.x, c.angular.z]).all() for c in cmds)
    assert learner.agent.in_episode or learner.episode > 0


@pytest.mark.parametrize('sonar_input', ['ring', 'range'])
def test_the_learner_takes_the_sonar_as_a_ring_cloud_or_as_range_messages(ros, sonar_input):
    from sensor_msgs.msg import PointCloud2, Range
    from sim_bridge import messages as conv
    from sim_bridge.sensors import SonarSpec

    learner = _node(LearnerNode, ros, reset_service='', sonar_input=sonar_input)
    ranges, only = [1.25, float('inf'), 0.5, 2.0], [6, 7, 8, 9]
    ring = ros.probe.create_publisher(PointCloud2, 'sonar_ring', 10)
    single = ros.probe.create_publisher(Range, 'sonar', 10)
    pub = ring if sonar_input == 'ring' else single
    assert ros.spin_until(lambda: pub.get_subscription_count() > 0)
    assert (ring if pub is single else single).get_subscription_count() == 0
    if sonar_input == 'ring':
        ring.publish(conv.sonar_ring(ranges, SonarSpec(), 7.5, only=only))
    else:
        for m in conv.sonar_ranges(ranges, SonarSpec(), 7.5, only=only):
            single.publish(m)
    sonar = learner.agent.stepper.sonar
    assert ros.spin_until(lambda: sonar.at(7.5)[0].size == 4)
    got, bearings = sonar.at(7.5)
    assert got.tolist() == ranges
    assert np.allclose(bearings, np.radians(np.asarray(SonarSpec().bearings_deg)[only]))


def test_scans_from_another_clock_are_dropped_and_a_second_publisher_is_reported(ros):
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import LaserScan

    learner = _node(LearnerNode, ros, reset_service='')
    scan_pub = ros.probe.create_publisher(LaserScan, 'scan', 10)
    other = ros.probe.create_publisher(LaserScan, 'scan', 10)
    odom_pub = ros.probe.create_publisher(Odometry, 'ground_truth', 10)
    assert ros.spin_until(lambda: scan_pub.get_subscription_count() > 0)
    for k in range(10):
        odom_pub.publish(_pose_at(k + 1))
        for pub, sec in ((scan_pub, k + 1), (other, 1_700_000_000 + k)):
            pub.publish(_scan_at(sec, [5.0] * 181))
        ros.spin_for(0.05)
    assert ros.spin_until(lambda: learner.scan_check.dropped >= 5)
    assert learner.agent.in_episode  # the scans of the pose's clock are acted on
    assert ros.spin_until(lambda: learner.scan_publishers == 2, 5)


def test_results_that_cannot_be_written_are_kept_and_written_later(ros, tmp_path):
    """A results folder that is not there (a full disk behaves alike) costs no episode: the
    rows wait, the model is not saved ahead of them, and both catch up once writing works."""
    blocker = tmp_path / 'out'
    blocker.write_text('a file where the folder should be')
    results, model = blocker / 'results.csv', tmp_path / 'model.npz'
    _node(SimulatorNode, ros, lockstep=True, seed=1)
    learner = _node(LearnerNode, ros, episodes=3, max_steps=3, seed=2,
                    results_path=str(results), model_path=str(model))
    assert ros.spin_until(lambda: learner.episode >= 1, 60)
    assert learner._unwritten_rows and not model.exists()
    blocker.unlink()
    blocker.mkdir()
    assert ros.spin_until(lambda: learner.finished, 60)
    with open(results) as f:
        assert [int(r['episode']) for r in csv.DictReader(f)] == [1, 2, 3]
    assert load_model(str(model))[1]['episode'] == 3
