"""The recorder's compression, light profile, and what it does when the disk fails it."""

import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rvmtd_ros import recorder_node
from rvmtd_ros.recorder_node import RecorderNode
from sensor_msgs.msg import LaserScan, PointCloud2
from sim_bridge.messages import sonar_ring
from sim_bridge.sensors import SonarSpec
from std_msgs.msg import String

QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)


def _recorder(ros, bag, **params):
    return ros.add(RecorderNode(context=ros.ctx, parameter_overrides=[
        Parameter('bag_path', value=str(bag))] + [Parameter(k, value=v)
                                                 for k, v in params.items()]))


def _topics(bag):
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(bag)]) as reader:
        return {c.topic: c.msgcount for c in reader.connections}


def _size(bag):
    return sum(f.stat().st_size for f in Path(bag).iterdir())


def _publish(ros, recorders, n):
    """Publish ``n`` control periods' worth of simulator-like messages."""
    pubs = {t: ros.probe.create_publisher(m, t, QOS) for t, m in (
        ('scan', LaserScan), ('odom', Odometry), ('ground_truth', Odometry),
        ('sonar_ring', PointCloud2), ('cmd_vel', Twist))}
    ros.spin_until(lambda: all(p.get_subscription_count() >= len(recorders)
                               for p in pubs.values()), 10)
    for i in range(n):
        scan = LaserScan(angle_min=-1.57, angle_increment=0.0175, range_max=8.0)
        scan.ranges = [4.0 + 0.01 * ((i + k) % 37) for k in range(181)]
        scan.header.stamp.sec = i
        pubs['scan'].publish(scan)
        for t in ('odom', 'ground_truth'):
            odom = Odometry()
            odom.pose.pose.position.x = 0.01 * i
            odom.header.stamp.sec = i
            pubs[t].publish(odom)
        pubs['sonar_ring'].publish(sonar_ring([1.0 + 0.01 * i] * 4, SonarSpec(), i,
                                              only=[(4 * i + k) % 16 for k in range(4)]))
        pubs['cmd_vel'].publish(Twist())
        ros.spin_for(0.002)
    ros.spin_until(lambda: all(c >= (1 if t == 'scan' else n) for r in recorders
                               for t, c in r.counts.items() if t in pubs), 10)


def test_bags_are_compressed_by_default_and_the_light_profile_keeps_less(ros, tmp_path):
    full = _recorder(ros, tmp_path / 'none', compression='none')
    zstd = _recorder(ros, tmp_path / 'zstd')
    light = _recorder(ros, tmp_path / 'light', profile='light')
    _publish(ros, [full, zstd, light], 200)
    for r in (full, zstd, light):
        r.close()
    assert _topics(tmp_path / 'zstd') == _topics(tmp_path / 'none')  # the same messages
    assert _topics(tmp_path / 'none')['/scan'] == 200
    assert _size(tmp_path / 'zstd') <= _size(tmp_path / 'none') / 4
    got = _topics(tmp_path / 'light')
    assert '/sonar_ring' not in got and '/odom' not in got
    assert got['/scan'] == 40 and got['/ground_truth'] == 200  # every 5th scan
    assert _size(tmp_path / 'light') <= _size(tmp_path / 'none') / 10


def test_an_unwritable_folder_is_found_at_start_up(ros, tmp_path):
    (tmp_path / 'afile').write_text('x')
    with pytest.raises(ValueError, match='parameter bag_path: cannot write the bag'):
        _recorder(ros, tmp_path / 'afile' / 'bag')
    with pytest.raises(ValueError, match='MB free, under min_free_mb'):
        _recorder(ros, tmp_path / 'bag', min_free_mb=1e12)


def test_a_filling_disk_closes_a_readable_bag_and_the_node_stays_up(ros, tmp_path,
                                                                    monkeypatch):
    rec = _recorder(ros, tmp_path / 'bag')
    _publish(ros, [rec], 30)
    monkeypatch.setattr(recorder_node, 'free_mb', lambda path: 10.0)  # the disk fills up
    assert ros.spin_until(lambda: rec.writer is None, 5)  # checked every second
    assert 'under min_free_mb' in rec.stopped
    _publish(ros, [], 5)  # later messages are ignored, without an error
    assert _topics(tmp_path / 'bag')['/scan'] == 30


def test_a_failing_write_closes_a_readable_bag_in_a_real_process(ros, tmp_path):
    bag = tmp_path / 'bag'
    limit = 1_500_000  # bytes a file may grow to: the second 1 MiB chunk cannot be written

    def small_files():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails instead
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    proc = subprocess.Popen(
        [sys.executable, '-m', 'rvmtd_ros.recorder_node', '--ros-args', '-p',
         f'bag_path:={bag}', '-p', 'compression:=none', '-p', 'reserve_mb:=0.5'],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, preexec_fn=small_files,
        env=os.environ.copy())
    try:
        pub = ros.probe.create_publisher(String, 'episode_stats', QOS)
        assert ros.spin_until(lambda: pub.get_subscription_count() >= 1, 20)
        for i in range(30):  # 30 x 100 kB: 3 MB
            pub.publish(String(data=f'{i:03d}' + 'x' * 100_000))
            ros.spin_for(0.02)
        ros.spin_for(2.0)
        assert proc.poll() is None  # still up
        proc.send_signal(signal.SIGINT)
        out = proc.communicate(timeout=10)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert 'recording stopped: writing failed' in out
    n = _topics(bag)['/episode_stats']
    assert 5 <= n < 30  # the first chunk, written whole before the limit
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        got = [reader.deserialize(raw, c.msgtype).data[:3] for c, _, raw in reader.messages()]
    assert got == [f'{i:03d}' for i in range(n)]
