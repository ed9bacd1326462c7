"""The ROS 2 toolchain this package builds on works in the project's venv."""

import os
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import String


def test_in_process_publish_subscribe_on_a_private_context():
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=int(os.environ['ROS_DOMAIN_ID']))
    try:
        node = rclpy.create_node('toolchain_probe', context=ctx)
        got = []
        node.create_subscription(String, 'probe', lambda m: got.append(m.data), 10)
        pub = node.create_publisher(String, 'probe', 10)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        deadline = time.monotonic() + 10.0
        while not got and time.monotonic() < deadline:
            pub.publish(String(data='hello'))
            ex.spin_once(timeout_sec=0.05)
        assert got and got[0] == 'hello'
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
