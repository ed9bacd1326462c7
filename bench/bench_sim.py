"""Simulator speed: headless steps per second, and lockstep round trips over ROS.

Headless (one process, world S1, 100 Hz physics): physics alone (the baseline), physics
plus laser and sonar every step, and sensors at 10 Hz. The messages of one lockstep
observation (scan, four sonar ranges, two odometries), built fresh against refilled as the
simulator node does. Over ROS: command -> observation
round trips per second against a lockstep simulator process, beside a bare DDS ping-pong
between two processes measured in the same run (the floor). Run from the repo root:

    .venv/bin/python bench/bench_sim.py
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))

import numpy as np  # noqa: E402
from rvmtd_core.threads import limit_blas_threads  # noqa: E402
from sim_bridge.maps import load_map_yaml  # noqa: E402
from sim_bridge.sensors import LaserSpec  # noqa: E402
from sim_bridge.world import World  # noqa: E402
from sim_bridge.worlds import maps_dir  # noqa: E402


def headless(steps, laser_range):
    occ = load_map_yaml(os.path.join(maps_dir(), 's1.yaml'))
    w = World(occ, seed=0, laser=LaserSpec(range_max=laser_range))
    w.command(0.5, 0.4)
    out = {}
    for name, every in (('physics only', 0), ('sensors every step', 1),
                        ('sensors at 10 Hz', 10)):
        w.reset()
        w.command(0.5, 0.4)
        t0 = time.perf_counter()
        for i in range(steps):
            w.step()
            if every and i % every == 0:
                w.laser()
                w.sonar()
        out[name] = steps / (time.perf_counter() - t0)
    return out


def message_building(n, laser_range):
    """Microseconds to build one period's observation messages: fresh, and refilled."""
    from sim_bridge import messages as conv
    from sim_bridge.sensors import SonarSpec

    laser, sonar = LaserSpec(range_max=laser_range), SonarSpec()
    ranges = np.random.default_rng(0).uniform(0.1, laser_range, laser.beams)
    reuse = conv.ObservationMessages(laser, sonar)

    def fresh(t, only):
        conv.laser_scan(ranges, laser, t)
        conv.sonar_ranges(ranges[:4], sonar, t, only=only)
        conv.odometry((1.0, 2.0, 0.3), (0.5, 0.1), t, 'map')
        conv.odometry((1.0, 2.0, 0.3), (0.5, 0.1), t, 'odom')

    def refill(t, only):
        reuse.laser_scan(ranges, t)
        reuse.sonar_ranges(ranges[:4], t, only=only)
        reuse.odometry((1.0, 2.0, 0.3), (0.5, 0.1), t, 'map')
        reuse.odometry((1.0, 2.0, 0.3), (0.5, 0.1), t, 'odom')

    out = {}
    for name, build in (('built fresh', fresh), ('refilled', refill)):
        t0 = time.perf_counter()
        for i in range(n):
            build(0.1 * i, [(4 * i + j) % 16 for j in range(4)])
        out[name] = (time.perf_counter() - t0) / n * 1e6
    return out


def _wait(cond, timeout, executor):
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    return cond()


def over_ros(n):
    import rclpy
    from geometry_msgs.msg import Twist
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import LaserScan
    from std_msgs.msg import Header

    here = os.path.dirname(os.path.abspath(__file__))
    procs = [
        subprocess.Popen([sys.executable, os.path.join(here, 'echo_node.py')]),
        subprocess.Popen([sys.executable, '-m', 'sim_bridge.simulator_node', '--ros-args',
                          '-p', 'lockstep:=true', '-p', 'idle_republish:=0.5']),
    ]
    rclpy.init()
    node = rclpy.create_node('bench_probe')
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    got = {'pong': 0, 'scan': 0}
    node.create_subscription(Header, 'pong', lambda m: got.__setitem__('pong', got['pong'] + 1),
                             10)
    node.create_subscription(LaserScan, 'scan',
                             lambda m: got.__setitem__('scan', got['scan'] + 1), 10)
    ping = node.create_publisher(Header, 'ping', 10)
    cmd = node.create_publisher(Twist, 'cmd_vel', 10)
    results = {}
    try:
        for name, pub, key, msg in (('DDS ping-pong (floor)', ping, 'pong', Header()),
                                    ('lockstep cmd_vel -> scan', cmd, 'scan', Twist())):
            ok = _wait(lambda pub=pub, key=key: pub.get_subscription_count() > 0
                       and (key != 'scan' or got['scan'] > 0), 30, ex)
            if not ok:
                results[name] = float('nan')
                continue
            for _ in range(20):  # warm up
                k = got[key]
                pub.publish(msg)
                _wait(lambda k=k, key=key: got[key] > k, 5, ex)
            rtts = []
            for _ in range(n):
                k = got[key]
                t0 = time.perf_counter()
                pub.publish(msg)
                _wait(lambda k=k, key=key: got[key] > k, 5, ex)
                rtts.append(time.perf_counter() - t0)
            results[name] = (1.0 / np.mean(rtts), np.median(rtts) * 1e3,
                             np.percentile(rtts, 99) * 1e3)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        for p in procs:
            p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
    return results


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--steps', type=int, default=5000)
    ap.add_argument('--round-trips', type=int, default=500)
    ap.add_argument('--laser-range', type=float, default=8.0)
    a = ap.parse_args()
    print(f'headless, world s1, laser range {a.laser_range} m, one core:')
    res = headless(a.steps, a.laser_range)
    base = res['physics only']
    for name, v in res.items():
        print(f'  {name:22s} {v:10.0f} steps/s  ({v / base:.3f} of physics alone; '
              f'{v * 0.05:.0f}x real time at 20 Hz)')
    msgs = message_building(a.steps, a.laser_range)
    print('the messages of one observation (scan, 4 sonar, 2 odometry):')
    for name, us in msgs.items():
        print(f'  {name:22s} {us:10.1f} us  ({us / msgs["built fresh"]:.2f} of built fresh)')
    print('over ROS, two processes:')
    for name, v in over_ros(a.round_trips).items():
        if isinstance(v, float):
            print(f'  {name:26s} did not connect')
        else:
            print(f'  {name:26s} {v[0]:8.0f} round trips/s, median {v[1]:.3f} ms, '
                  f'p99 {v[2]:.3f} ms')


if __name__ == '__main__':
    limit_blas_threads()
    main()
