"""Test-wide settings and the in-process ROS harness.

ROS traffic stays on this host, in a domain of this run's own. The ``ros`` fixture gives a
private context per test, a probe node and one executor; rclpy is imported only there, so
the unit tests stay ROS-free.
"""

import os
import tempfile
import time

import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.setdefault('ROS_LOG_DIR', tempfile.mkdtemp(prefix='rvmtd-ros-log-'))
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + os.getpid() % 100))
os.environ.setdefault('MPLBACKEND', 'Agg')


class Harness:
    def __init__(self, ctx):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.ctx = ctx
        self.executor = SingleThreadedExecutor(context=ctx)
        self.nodes = []
        self.probe = rclpy.create_node('probe', context=ctx)
        self.add(self.probe)

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin_until(self, cond, timeout=10.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if cond():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        return cond()

    def spin_for(self, seconds):
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.02)

    def collect(self, msg_type, topic, qos=10):
        got = []
        self.probe.create_subscription(msg_type, topic, got.append, qos)
        return got


@pytest.fixture
def ros():
    import rclpy

    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ['ROS_DOMAIN_ID']))
    h = Harness(ctx)
    try:
        yield h
    finally:
        h.executor.shutdown()
        for n in h.nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
