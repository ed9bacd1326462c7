"""Fixtures for in-process node tests: a private context per test, one executor."""

import os
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor


class Harness:
    def __init__(self, ctx):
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
