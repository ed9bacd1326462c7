"""The simulator node hosting several robots: names, per-robot lockstep in worlds of their
own, the lockstep barrier of a shared world, resets, one shared world."""

import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseWithCovarianceStamped, Twist
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan
from sim_bridge.messages import seconds
from sim_bridge.simulator_node import SimulatorNode
from std_msgs.msg import Bool
from std_srvs.srv import Trigger


def make_sim(ros, **params):
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(SimulatorNode(context=ros.ctx, parameter_overrides=overrides))


def _stamps(msgs):
    return [seconds(m.header.stamp) for m in msgs]


def _command(ros, pubs, names):
    t = Twist()
    t.linear.x, t.angular.z = 0.3, 0.2
    for n in names:
        pubs[n].publish(t)


def _settle(ros, truth):
    """Wait until every robot's observation of the period is in (robot 0's comes first)."""
    assert ros.spin_until(lambda: len({len(v) for v in truth.values()}) == 1)


def _setup(ros, robots=2, **params):
    sim = make_sim(ros, lockstep=True, robots=robots, idle_republish=100.0, **params)
    names = [f'robot_{k}' for k in range(robots)]
    truth = {n: ros.collect(Odometry, f'{n}/ground_truth') for n in names}
    cmd = {n: ros.probe.create_publisher(Twist, f'{n}/cmd_vel', 10) for n in names}
    assert ros.spin_until(lambda: all(c.get_subscription_count() > 0 for c in cmd.values()))
    ros.spin_for(0.3)
    return sim, names, truth, cmd


def test_each_robot_has_its_own_topics_and_a_world_seeded_of_its_own(ros):
    sim = make_sim(ros, lockstep=True, robots=3, seed=5)
    single = SimulatorNode(context=ros.ctx, parameter_overrides=[
        Parameter('lockstep', value=True), Parameter('seed', value=5)])
    try:
        # robot 0 of several starts where a lone robot of the same seed does
        assert np.array_equal(sim.robots[0].world.pose, single.world.pose)
    finally:
        single.destroy_node()
    poses = [tuple(r.world.pose) for r in sim.robots]
    assert len(set(poses)) == 3  # robots differ
    topics = dict(ros.probe.get_topic_names_and_types())
    for k in range(3):
        for t in ('scan', 'sonar', 'odom', 'ground_truth', 'collision', 'cmd_vel'):
            assert f'/robot_{k}/{t}' in topics, (k, t)
    assert '/scan' not in topics and '/cmd_vel' not in topics
    assert '/map' in topics and '/clock' in topics
    services = dict(ros.probe.get_service_names_and_types())
    assert {f'/robot_{k}/reset_robot' for k in range(3)} <= set(services)
    assert sim.robots[0].world.caster is sim.robots[2].world.caster  # one ray caster


def test_robots_of_worlds_of_their_own_advance_on_their_own_commands_without_waiting(ros):
    # a stall timeout far longer than the test: robot_0 must not wait for robot_1 at all
    sim, names, truth, cmd = _setup(ros, stall_timeout=60.0)
    clock = ros.collect(Clock, '/clock', 100)
    t0, t1 = (sim.robots[k].world.time for k in (0, 1))
    x0, y0, _ = sim.robots[0].world.pose
    n0, n1 = len(truth['robot_0']), len(truth['robot_1'])
    start = time.monotonic()
    for k in range(1, 6):  # robot_1 never commands
        before = len(truth['robot_0'])
        _command(ros, cmd, ['robot_0'])
        assert ros.spin_until(lambda b=before: len(truth['robot_0']) > b, 2.0), k
    assert time.monotonic() - start < 5.0
    ros.spin_for(0.1)
    stamps = _stamps(truth['robot_0'][n0:])
    assert np.allclose(stamps, t0 + 0.1 * np.arange(1, 6), atol=1e-6)  # a period a command
    p = truth['robot_0'][-1].pose.pose.position
    assert math.hypot(p.x - x0, p.y - y0) > 0.05  # it drove
    ros.spin_for(0.2)
    assert len(truth['robot_1']) == n1 and sim.robots[1].world.time == t1  # stood still
    # /clock: the newest robot's time, never back
    assert ros.spin_until(lambda: clock and seconds(clock[-1].clock) == pytest.approx(
        stamps[-1]))
    ticks = [seconds(c.clock) for c in clock]
    assert ticks == sorted(ticks)
    # robot_1's first command steps it one period from its own time, behind robot_0's
    _command(ros, cmd, ['robot_1'])
    assert ros.spin_until(lambda: len(truth['robot_1']) > n1)
    assert _stamps(truth['robot_1'][-1:])[0] == pytest.approx(t1 + 0.1)
    assert _stamps(truth['robot_1'][-1:])[0] < stamps[-1] - 0.3
    ros.spin_for(0.2)
    ticks = [seconds(c.clock) for c in clock]
    assert ticks == sorted(ticks) and ticks[-1] == pytest.approx(stamps[-1])


def test_a_reset_of_a_robot_in_its_own_world_is_observed_at_once(ros):
    sim, names, truth, cmd = _setup(ros, stall_timeout=60.0)
    client = ros.probe.create_client(Trigger, 'robot_1/reset_robot')
    assert client.wait_for_service(timeout_sec=5.0)
    t0, t1 = (sim.robots[k].world.time for k in (0, 1))
    n0, n1 = len(truth['robot_0']), len(truth['robot_1'])
    fut = client.call_async(Trigger.Request())
    assert ros.spin_until(fut.done)
    assert fut.result().success
    assert ros.spin_until(lambda: len(truth['robot_1']) > n1, 2.0)  # no period needed
    p = truth['robot_1'][-1].pose.pose.position
    assert np.allclose((p.x, p.y), sim.robots[1].world.pose[:2])  # the reset pose
    assert _stamps(truth['robot_1'][-1:])[0] == pytest.approx(t1 + 0.01)  # a 10 ms step
    assert len(truth['robot_0']) == n0 and sim.robots[0].world.time == t0


def test_a_period_of_a_shared_world_advances_every_robot_once_all_have_commanded(ros):
    sim, names, truth, cmd = _setup(ros, shared_world=True)
    n0 = {n: len(truth[n]) for n in names}
    _command(ros, cmd, ['robot_0'])
    ros.spin_for(0.5)
    assert all(len(truth[n]) == n0[n] for n in names)  # robot 1 has not commanded yet
    for k in range(1, 4):
        _command(ros, cmd, names)
        assert ros.spin_until(lambda k=k: all(len(truth[n]) >= n0[n] + k for n in names))
    ros.spin_for(0.2)
    assert all(len(truth[n]) == n0[n] + 3 for n in names)  # one observation per period
    stamps = [_stamps(truth[n][-3:]) for n in names]
    assert stamps[0] == stamps[1]  # one sim time
    assert np.allclose(np.diff(stamps[0]), 0.1, atol=1e-6)
    assert sim.robots[0].world.time == sim.robots[1].world.time


def test_a_robot_that_stops_commanding_holds_the_others_only_for_the_stall_timeout(ros):
    sim, names, truth, cmd = _setup(ros, stall_timeout=0.5, watchdog_timeout=0.25,
                                    shared_world=True)
    for _ in range(2):  # both drive
        n = len(truth['robot_0'])
        _command(ros, cmd, names)
        assert ros.spin_until(lambda n=n: len(truth['robot_0']) > n)
    assert sim.robots[1].world.cmd != (0.0, 0.0)
    _settle(ros, truth)
    n = {r: len(truth[r]) for r in names}
    for _ in range(6):  # robot 1 goes silent; robot 0 goes on, at most a timeout later each
        before = len(truth['robot_0'])
        _command(ros, cmd, ['robot_0'])
        assert ros.spin_until(lambda b=before: len(truth['robot_0']) > b, 3.0)
    _settle(ros, truth)
    ros.spin_for(0.1)
    assert len(truth['robot_1']) - n['robot_1'] == len(truth['robot_0']) - n['robot_0'] == 6
    assert sim.robots[1].world.cmd == (0.0, 0.0)  # its watchdog stopped it
    assert _stamps(truth['robot_1'][-1:]) == _stamps(truth['robot_0'][-1:])
    # it takes part again from its next command: then it is waited for
    _command(ros, cmd, ['robot_1'])
    ros.spin_for(0.2)
    before = len(truth['robot_0'])
    _command(ros, cmd, ['robot_0'])
    assert ros.spin_until(lambda: len(truth['robot_0']) > before, 0.4)


def test_a_reset_in_a_shared_world_is_observed_at_the_next_period_with_one_sim_time(ros):
    sim, names, truth, cmd = _setup(ros, shared_world=True)
    client = ros.probe.create_client(Trigger, 'robot_1/reset_robot')
    assert client.wait_for_service(timeout_sec=5.0)
    before = len(truth['robot_1'])
    _command(ros, cmd, names)
    assert ros.spin_until(lambda: len(truth['robot_1']) > before)
    _settle(ros, truth)
    n1 = len(truth['robot_1'])
    _command(ros, cmd, ['robot_0'])  # robot 0 commands; robot 1 is reset instead
    fut = client.call_async(Trigger.Request())
    assert ros.spin_until(fut.done)
    assert fut.result().success
    assert ros.spin_until(lambda: len(truth['robot_1']) > n1)
    p = truth['robot_1'][-1].pose.pose.position
    assert np.allclose((p.x, p.y), sim.robots[1].world.pose[:2])  # the reset pose
    assert truth['robot_1'][-1].twist.twist.linear.x == 0.0
    assert _stamps(truth['robot_1'][-1:]) == _stamps(truth['robot_0'][-1:])
    assert sim.robots[0].world.time == sim.robots[1].world.time


def test_an_offset_names_the_robots_and_the_clock_can_be_left_to_another_process(ros):
    make_sim(ros, lockstep=True, robots=1, robot_offset=2, publish_clock=False,
             idle_republish=0.1)
    scans = ros.collect(LaserScan, 'robot_2/scan')
    clock = ros.collect(Clock, '/clock')
    assert ros.spin_until(lambda: len(scans) >= 2)
    ros.spin_for(0.3)
    assert clock == [] and ros.probe.count_publishers('/clock') == 0


@pytest.mark.parametrize('params, message', [
    (dict(robots=0), 'robots'), (dict(robot_offset=-1), 'robot_offset'),
    (dict(stall_timeout=0.0), 'stall_timeout'),
])
def test_bad_robot_parameters_are_refused_by_name(ros, params, message):
    with pytest.raises(ValueError, match=message):
        make_sim(ros, **params)


def test_free_running_robots_advance_together_and_a_reset_shows_at_the_next_tick(ros):
    sim = make_sim(ros, robots=2, real_time_factor=5.0)
    truth = {n: ros.collect(Odometry, f'{n}/ground_truth', 50) for n in ('robot_0', 'robot_1')}
    assert ros.spin_until(lambda: all(len(v) >= 5 for v in truth.values()))
    client = ros.probe.create_client(Trigger, 'robot_0/reset_robot')
    assert client.wait_for_service(timeout_sec=5.0)
    fut = client.call_async(Trigger.Request())
    assert ros.spin_until(fut.done) and fut.result().success
    n = len(truth['robot_0'])
    assert ros.spin_until(lambda: len(truth['robot_0']) > n + 1)
    p = truth['robot_0'][-1].pose.pose.position
    assert np.allclose((p.x, p.y), sim.robots[0].world.pose[:2], atol=1e-6)
    assert sim.robots[0].world.time == sim.robots[1].world.time  # one sim time still
    stamps0 = set(_stamps(truth['robot_0']))
    assert len(stamps0 & set(_stamps(truth['robot_1']))) >= 5


def _open_line(sim, length):
    """A pose ``(x, y)`` in the map with the segment to ``(x + length, y)`` well clear of
    walls (the robots' discs and the beam between them fit) and of the robots now."""
    w = sim.robots[0].world
    now = np.array([r.world.pose[:2] for r in sim.robots])
    ys, xs = np.mgrid[0:w.map.height:4, 0:w.map.width:4]
    ts = np.linspace(0.0, length, 7)
    for r, c in zip(ys.ravel(), xs.ravel()):
        x, y = (float(v) for v in w.map.cell_to_world(r, c))
        if all(w.pose_is_free(x + t, y, margin=0.5) for t in ts) and (
                np.hypot(now[:, 0, None] - (x + ts), now[:, 1, None] - y) > 1.0).all():
            return x, y
    raise AssertionError('no open line in the map')


def _set_pose(ros, sim, slot, pub, x, y, yaw):
    msg = PoseWithCovarianceStamped()
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    pub.publish(msg)
    assert ros.spin_until(lambda: np.allclose(sim.robots[slot].world.pose[:2], (x, y)))


def test_robots_of_a_shared_world_see_and_meet_each_other(ros):
    sim, names, truth, cmd = _setup(ros, shared_world=True)
    assert sim.shared is not None and [r.world for r in sim.robots] == sim.shared.worlds
    scans = ros.collect(LaserScan, 'robot_0/scan', 50)
    hits = {n: ros.collect(Bool, f'{n}/collision', 50) for n in names}
    poses = {n: ros.probe.create_publisher(PoseWithCovarianceStamped, f'{n}/initialpose', 10)
             for n in names}
    assert ros.spin_until(lambda: all(p.get_subscription_count() > 0 for p in poses.values()))
    gap = 1.5  # robot_1 1.5 m ahead of robot_0, across its line of sight
    x, y = _open_line(sim, gap)
    _set_pose(ros, sim, 1, poses['robot_1'], x + gap, y, math.pi / 2)
    _set_pose(ros, sim, 0, poses['robot_0'], x, y, 0.0)
    radius = sim.robots[1].world.robot.radius
    offset = sim.robots[0].world.laser_spec.offset

    def period(v0, first=False):
        """One lockstep period, robot_0 commanding ``v0`` m/s and robot_1 standing; wait
        until every robot's observation of it is in."""
        t, n = sim.shared.time, {k: len(v) for k, v in hits.items()}
        go = Twist()
        go.linear.x = v0
        cmd['robot_0'].publish(go)
        if first:  # the one world waits for every robot's command
            ros.spin_for(0.3)
            assert sim.shared.time == t
        cmd['robot_1'].publish(Twist())
        assert ros.spin_until(lambda: sim.shared.time > t)
        assert sim.shared.time == pytest.approx(t + 0.1)  # stepped once for the period
        now = sim.shared.time
        assert ros.spin_until(lambda: scans and all(
            v and seconds(v[-1].header.stamp) == pytest.approx(now)
            for v in (*truth.values(), scans)) and all(
            len(v) > n[k] for k, v in hits.items()))

    period(0.0, first=True)  # at rest
    ahead = scans[-1].ranges[len(scans[-1].ranges) // 2]  # the beam straight ahead
    assert ahead == pytest.approx(gap - offset - radius, abs=1e-5)  # robot_1's disc
    p = truth['robot_1'][-1].pose.pose.position
    assert (p.x, p.y) == pytest.approx((x + gap, y))
    # robot_0 drives into robot_1, which stands: a collision for both, no overlap
    for _ in range(40):
        period(0.5)
        if hits['robot_0'][-1].data:
            break
    assert hits['robot_0'][-1].data and hits['robot_1'][-1].data  # both, the same period
    assert not any(m.data for m in hits['robot_1'][:-1])  # not before
    a, b = (sim.robots[k].world.pose[:2] for k in (0, 1))
    assert np.hypot(*(a - b)) > 2 * radius - 0.01
