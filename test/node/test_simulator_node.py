import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseWithCovarianceStamped, Twist, TwistStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan, PointCloud2, PointField, Range
from sim_bridge import messages as conv
from sim_bridge.messages import seconds
from sim_bridge.sensors import LaserSpec, SonarSpec
from sim_bridge.simulator_node import SimulatorNode
from std_msgs.msg import Bool
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


def make_sim(ros, **params):
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    return ros.add(SimulatorNode(context=ros.ctx, parameter_overrides=overrides))


def call(ros, srv_type, name, request):
    client = ros.probe.create_client(srv_type, name)
    assert client.wait_for_service(timeout_sec=5.0)
    fut = client.call_async(request)
    assert ros.spin_until(fut.done)
    return fut.result()


def test_topics_types_frames_and_latched_map(ros):
    make_sim(ros, lockstep=True)
    scans = ros.collect(LaserScan, 'scan')
    sonar = ros.collect(Range, 'sonar', 32)
    odom = ros.collect(Odometry, 'odom')
    truth = ros.collect(Odometry, 'ground_truth')
    clock = ros.collect(Clock, '/clock')
    coll = ros.collect(Bool, 'collision')
    cmd = ros.probe.create_publisher(Twist, 'cmd_vel', 10)
    assert ros.spin_until(lambda: cmd.get_subscription_count() > 0)
    for k in range(1, 5):  # one control period each: 4 transducers fire per period
        cmd.publish(Twist())
        assert ros.spin_until(lambda k=k: len({seconds(m.header.stamp) for m in scans}) >= k)
    assert ros.spin_until(lambda: scans and odom and truth and len(sonar) >= 16 and clock
                          and coll)
    s = scans[-1]
    assert s.header.frame_id == 'laser' and len(s.ranges) == 181
    assert s.angle_min == pytest.approx(-math.pi / 2) and s.angle_max == pytest.approx(math.pi / 2)
    assert {m.header.frame_id for m in sonar[-16:]} == {f'sonar_{i}' for i in range(16)}
    assert all(m.radiation_type == Range.ULTRASOUND for m in sonar)
    assert odom[-1].header.frame_id == 'odom' and odom[-1].child_frame_id == 'base_link'
    assert truth[-1].header.frame_id == 'map'
    assert seconds(clock[-1].clock) > 0
    # a late subscriber still gets the map and the landmark (transient local)
    maps = ros.collect(OccupancyGrid, 'map', LATCHED)
    marks = ros.collect(Marker, 'landmark', LATCHED)
    assert ros.spin_until(lambda: maps and marks)
    assert maps[0].info.width == 300 and maps[0].info.height == 200
    assert maps[0].info.resolution == pytest.approx(0.05)
    assert marks[0].pose.position.x == pytest.approx(13.0)


def _lockstep_run(ros, n=8, seed=4):
    sim = make_sim(ros, lockstep=True, seed=seed)
    truth = ros.collect(Odometry, 'ground_truth')
    cmd = ros.probe.create_publisher(Twist, 'cmd_vel', 10)
    assert ros.spin_until(lambda: cmd.get_subscription_count() > 0)
    ros.spin_for(0.2)
    start = len(truth)
    stamps, poses = [], []
    for _ in range(n):
        t = Twist()
        t.linear.x, t.angular.z = 0.4, 0.3
        before = len(truth)
        cmd.publish(t)
        assert ros.spin_until(lambda before=before: len(truth) > before)
        stamps.append(seconds(truth[-1].header.stamp))
        p = truth[-1].pose.pose.position
        poses.append((p.x, p.y))
    assert len(truth) - start == n  # one observation per command, no more
    return sim, np.array(stamps), np.array(poses)


def test_reused_observation_messages_equal_freshly_built_ones():
    laser, sonar = LaserSpec(range_max=8.0), SonarSpec()
    msgs = conv.ObservationMessages(laser, sonar)
    rng = np.random.default_rng(3)
    for k, t in enumerate([0.1, 0.2, 12.345678901, 3e4]):
        scan = np.where(rng.random(laser.beams) < 0.1, np.inf, rng.uniform(0.1, 8, laser.beams))
        assert msgs.laser_scan(scan, t) == conv.laser_scan(scan, laser, t)
        only = [(4 * k + j) % 16 for j in range(4)]
        ranges = rng.uniform(0.1, 5.0, 4)
        assert msgs.sonar_ranges(ranges, t, only=only) == conv.sonar_ranges(
            ranges, sonar, t, only=only)
        for frame in ('map', 'odom'):
            pose, vel = rng.uniform(-5, 5, 3), rng.uniform(-1, 1, 2)
            assert msgs.odometry(pose, vel, t, frame) == conv.odometry(pose, vel, t, frame)
        assert msgs.clock(t) == Clock(clock=conv.stamp(t))
        for collided in (True, False, np.bool_(True)):
            assert msgs.collision(collided) == Bool(data=bool(collided))


def _fields(msg, decoded, path=''):
    """Every leaf field of ``msg`` (an rclpy message) against the same field of
    ``decoded``, as ``(path, rclpy value, decoded value)``."""
    out = []
    for name in msg.get_fields_and_field_types():
        a, b = getattr(msg, name), getattr(decoded, name)
        if hasattr(a, 'get_fields_and_field_types'):
            out += _fields(a, b, f'{path}{name}.')
        else:
            out.append((path + name, a, b))
    return out


def test_raw_decoded_messages_carry_what_rclpy_would_build():
    """The learner takes its sensor messages serialized and decodes them with rosbags: each
    field must equal what rclpy's own deserialization gives, NaN and inf included."""
    laser, sonar = LaserSpec(range_max=8.0), SonarSpec()
    rng = np.random.default_rng(5)
    scan = np.where(rng.random(laser.beams) < 0.2, np.inf, rng.uniform(0.1, 8, laser.beams))
    scan[3], scan[7] = np.nan, -np.inf
    odom = conv.odometry(rng.uniform(-5, 5, 3), rng.uniform(-1, 1, 2), 12.345678901, 'odom')
    messages = [conv.laser_scan(scan, laser, 3e4 + 0.1),
                *conv.sonar_ranges(rng.uniform(0.1, 5.0, 4), sonar, 7.25, only=[3, 4, 5, 15]),
                odom, Twist()]
    messages[-1].linear.x, messages[-1].angular.z = 0.3, -0.7
    for msg in messages:
        data = serialize_message(msg)
        want = deserialize_message(data, type(msg))
        got = conv.cdr_decoder(type(msg))(data)
        for path, a, b in _fields(want, got):
            same = a == b if isinstance(a, str) else np.array_equal(
                np.asarray(a, dtype=float), np.asarray(b, dtype=float), equal_nan=True)
            assert same, (type(msg).__name__, path, a, b)
    decode = conv.cdr_decoder(Odometry)
    with pytest.raises(ValueError, match='do not decode as nav_msgs/msg/Odometry'):
        decode(serialize_message(messages[-1]))  # a Twist is too short for an Odometry


def test_a_sonar_ring_cloud_gives_its_readings_whatever_its_layout_or_it_says_why():
    spec = SonarSpec()
    ranges, only = [1.5, np.inf, 0.25, -np.inf], [15, 0, 1, 2]
    msg = conv.sonar_ring(ranges, spec, 4.5, only=only)
    index, got = conv.sonar_ring_readings(msg)
    assert index.tolist() == only and np.array_equal(got, ranges)
    pts = np.frombuffer(bytes(msg.data), dtype='<f4').reshape(4, 5)
    # the echo at the ring's radius plus the range along the transducer's bearing
    b = np.radians(spec.bearings_deg[15])
    assert np.allclose(pts[0, :2], (spec.ring_radius + 1.5) * np.array([np.cos(b), np.sin(b)]))
    assert np.isnan(pts[1, :3]).all()  # no echo: no point
    # another publisher's layout: ring a uint8 first, range a big-endian float64 after it
    other = PointCloud2(height=1, width=2, point_step=9, row_step=18, is_bigendian=True)
    other.fields = [PointField(name='ring', offset=0, datatype=PointField.UINT8, count=1),
                    PointField(name='range', offset=1, datatype=PointField.FLOAT64, count=1)]
    other.data = bytes([3]) + np.array([2.5], '>f8').tobytes() + bytes([9]) + np.array(
        [0.5], '>f8').tobytes()
    index, got = conv.sonar_ring_readings(other)
    assert index.tolist() == [3, 9] and got.tolist() == [2.5, 0.5]
    other.data = other.data[:-1]
    with pytest.raises(ValueError, match='2 points of 9 bytes has only 17 bytes'):
        conv.sonar_ring_readings(other)
    other.point_step = 8
    with pytest.raises(ValueError, match='points of 8 bytes cannot hold its fields'):
        conv.sonar_ring_readings(other)
    other.fields = other.fields[1:]
    with pytest.raises(ValueError, match="integer field 'ring'"):
        conv.sonar_ring_readings(other)


def test_lockstep_advances_one_control_period_per_command(ros):
    sim, stamps, poses = _lockstep_run(ros)
    assert np.allclose(np.diff(stamps), 0.1, atol=1e-6)
    assert np.hypot(*(poses[-1] - poses[0])) > 0.05  # it moved


@pytest.mark.parametrize('per_period', [4, 16])
def test_sonar_ring_fires_in_sequence(ros, per_period):
    make_sim(ros, lockstep=True, sonar_per_period=per_period, idle_republish=100.0)
    sonar = ros.collect(Range, 'sonar', 64)
    rings = ros.collect(PointCloud2, 'sonar_ring', 64)
    scans = ros.collect(LaserScan, 'scan')
    cmd = ros.probe.create_publisher(Twist, 'cmd_vel', 10)
    assert ros.spin_until(lambda: cmd.get_subscription_count() > 0)
    for k in range(1, 5):
        cmd.publish(Twist())
        assert ros.spin_until(lambda k=k: len(scans) >= k)
    assert ros.spin_until(lambda: len(sonar) >= 4 * per_period)
    fired = [int(m.header.frame_id.split('_')[1]) for m in sonar[-4 * per_period:]]
    # the start-up observation fired the whole ring; the ring carries on from there
    assert fired == [j % 16 for j in range(4 * per_period)]
    # sonar_ring carries the same readings, one message per period
    assert ros.spin_until(lambda: len(rings) >= 4)
    ring = [(seconds(c.header.stamp), i, r) for c in rings[-4:]
            for i, r in zip(*conv.sonar_ring_readings(c))]
    single = [(seconds(m.header.stamp), int(m.header.frame_id.split('_')[1]), m.range)
              for m in sonar[-4 * per_period:]]
    assert ring == single
    assert all(c.width == per_period and c.header.frame_id == 'base_link' for c in rings[-4:])


@pytest.mark.parametrize('reset_ring', [True, False])
def test_a_reset_fires_the_whole_ring_at_the_reset_time(ros, reset_ring):
    make_sim(ros, lockstep=True, reset_ring=reset_ring, idle_republish=0.2)
    sonar = ros.collect(Range, 'sonar', 64)
    scans = ros.collect(LaserScan, 'scan')

    def fired_at(t):
        return sorted({int(m.header.frame_id.split('_')[1]) for m in sonar
                       if seconds(m.header.stamp) == t})

    assert ros.spin_until(lambda: len(scans) >= 1)
    start = seconds(scans[0].header.stamp)
    assert ros.spin_until(lambda: len(fired_at(start)) >= 4)
    assert call(ros, Trigger, 'reset_robot', Trigger.Request()).success
    assert ros.spin_until(lambda: seconds(scans[-1].header.stamp) > start)
    t = seconds(scans[-1].header.stamp)
    expected = list(range(16)) if reset_ring else [4, 5, 6, 7]
    ros.spin_until(lambda: fired_at(t) == expected, 5)
    assert fired_at(t) == expected


def test_an_idle_lockstep_simulator_repeats_its_observation_without_firing_the_ring(ros):
    """Repeats are for subscribers that join late: they must see the ring where a
    subscriber that was there from the start sees it, or the learner's run would depend
    on how long discovery took."""
    make_sim(ros, lockstep=True, idle_republish=0.1)
    sonar = ros.collect(Range, 'sonar', 64)
    scans = ros.collect(LaserScan, 'scan')
    assert ros.spin_until(lambda: len(scans) >= 4, 10)
    assert len({seconds(m.header.stamp) for m in scans}) == 1  # the same observation
    fired = {m.header.frame_id for m in sonar}
    assert fired == {f'sonar_{i}' for i in range(16)}, fired  # the start-up's whole ring


def test_same_seed_gives_the_same_lockstep_trajectory(ros):
    first, _, p1 = _lockstep_run(ros, seed=9)
    ros.executor.remove_node(first)
    ros.nodes.remove(first)
    first.destroy_node()
    _, _, p2 = _lockstep_run(ros, seed=9)
    assert np.array_equal(p1, p2)
    assert np.ptp(p1[:, 0]) > 0


def test_clock_stays_monotonic_across_resets_and_teleports(ros):
    sim = make_sim(ros, lockstep=True)
    clock = ros.collect(Clock, '/clock')
    cmd = ros.probe.create_publisher(Twist, 'cmd_vel', 10)
    pose_pub = ros.probe.create_publisher(PoseWithCovarianceStamped, 'initialpose', 10)
    assert ros.spin_until(lambda: cmd.get_subscription_count() > 0)
    for _ in range(3):
        for _ in range(3):
            cmd.publish(Twist())
            ros.spin_for(0.05)
        res = call(ros, Trigger, 'reset_robot', Trigger.Request())
        assert res.success, res.message
        x, y, _ = sim.world.pose  # reset poses keep reset_clearance (default 0.6 m)
        assert sim.world.clear[sim.map.world_to_cell(x, y)] > 0.6
    p = PoseWithCovarianceStamped()
    p.pose.pose.position.x, p.pose.pose.position.y, p.pose.pose.orientation.w = 2.0, 5.0, 1.0
    pose_pub.publish(p)
    ros.spin_for(0.3)
    t = [seconds(c.clock) for c in clock]
    assert len(t) > 10 and t[0] > 0
    assert all(b >= a for a, b in zip(t, t[1:]))


def test_watchdog_stops_the_robot_when_commands_stop(ros):
    sim = make_sim(ros, real_time_factor=5.0, watchdog_timeout=0.3)
    truth = ros.collect(Odometry, 'ground_truth')
    cmd = ros.probe.create_publisher(Twist, 'cmd_vel', 10)
    assert ros.spin_until(lambda: cmd.get_subscription_count() > 0)
    t = Twist()
    t.angular.z = 1.0  # turn in place: safe anywhere
    cmd.publish(t)
    assert ros.spin_until(lambda: truth and truth[-1].twist.twist.angular.z > 0.5, 5)
    assert ros.spin_until(lambda: truth[-1].twist.twist.angular.z == 0.0, 5)
    assert sim.world.cmd == (0.0, 0.0)


def test_bad_messages_are_rejected_and_the_node_keeps_running(ros):
    sim = make_sim(ros, lockstep=True)
    truth = ros.collect(Odometry, 'ground_truth')
    cmd = ros.probe.create_publisher(Twist, 'cmd_vel', 10)
    pose_pub = ros.probe.create_publisher(PoseWithCovarianceStamped, 'initialpose', 10)
    assert ros.spin_until(lambda: cmd.get_subscription_count() > 0)
    before_pose = sim.world.pose.copy()
    bad = Twist()
    bad.linear.x = float('nan')
    cmd.publish(bad)
    off = PoseWithCovarianceStamped()
    off.pose.pose.position.x, off.pose.pose.orientation.w = 500.0, 1.0
    pose_pub.publish(off)
    ros.spin_for(0.3)
    assert np.allclose(sim.world.pose, before_pose)
    n = len(truth)
    cmd.publish(Twist())
    assert ros.spin_until(lambda: len(truth) > n)  # still stepping


def test_pause_service_and_stamped_commands(ros):
    sim = make_sim(ros, lockstep=True, use_stamped_cmd_vel=True)
    truth = ros.collect(Odometry, 'ground_truth')
    cmd = ros.probe.create_publisher(TwistStamped, 'cmd_vel', 10)
    assert ros.spin_until(lambda: cmd.get_subscription_count() > 0)
    assert call(ros, SetBool, 'pause', SetBool.Request(data=True)).success
    t0 = sim.world.time
    cmd.publish(TwistStamped())
    ros.spin_for(0.2)
    assert sim.world.time == t0  # paused: no stepping
    assert call(ros, SetBool, 'pause', SetBool.Request(data=False)).message == 'running'
    n = len(truth)
    cmd.publish(TwistStamped())
    assert ros.spin_until(lambda: len(truth) > n)
    assert sim.world.time > t0


@pytest.mark.parametrize('params, message', [
    (dict(physics_rate=-5.0), 'physics_rate'),
    (dict(world='/no/such/world.yaml'), 'world'),
    (dict(watchdog_timeout=0.0), 'watchdog_timeout'),
    (dict(sonar_per_period=0), 'sonar_per_period'),
    (dict(sonar_per_period=17), 'sonar_per_period'),
    (dict(reset_clearance=-1.0), 'reset_clearance'),
])
def test_invalid_parameters_are_refused_naming_the_parameter(ros, params, message):
    with pytest.raises(ValueError, match=message):
        make_sim(ros, **params)


@pytest.mark.parametrize('rtf', [1.0, 4.0])
def test_free_running_rate_follows_the_real_time_factor(ros, rtf):
    sim = make_sim(ros, real_time_factor=rtf, control_period=0.1)
    scans = ros.collect(LaserScan, 'scan')
    assert ros.spin_until(lambda: len(scans) > 2)
    n0, t0, s0 = len(scans), time.monotonic(), sim.world.time
    ros.spin_for(1.5)
    rate = (len(scans) - n0) / (time.monotonic() - t0)
    assert rate == pytest.approx(10.0 * rtf, rel=0.3)
    sim_rate = (sim.world.time - s0) / (time.monotonic() - t0)
    assert sim_rate == pytest.approx(rtf, rel=0.3)
    info = ros.probe.get_publishers_info_by_topic('scan')
    assert info and info[0].qos_profile.reliability == ReliabilityPolicy.RELIABLE
    assert ros.probe.get_publishers_info_by_topic('map')[0].qos_profile.durability == \
        DurabilityPolicy.TRANSIENT_LOCAL
