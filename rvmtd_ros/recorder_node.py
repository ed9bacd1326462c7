"""The ``recorder`` node: writes the episode topics to a rosbag2 bag (MCAP, version 9).

Run: ``ros2 run rvmtd_ros recorder --ros-args -p bag_path:=runs/bag`` or ``rvmtd-recorder``.

Messages are taken serialised (no decode, no re-encode) and written through the
``rosbags`` library, which writes bags Jazzy's ``ros2 bag`` reads. Episode boundaries are
the ``episode_stats`` messages: each closes an episode. Ctrl-C closes the bag cleanly.
"""

from __future__ import annotations

import os
import sys

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import LaserScan, Range
from sim_bridge.run_node import run_node
from std_msgs.msg import Bool, String

TOPICS = {
    'scan': (LaserScan, 'sensor_msgs/msg/LaserScan'),
    'sonar': (Range, 'sensor_msgs/msg/Range'),
    'odom': (Odometry, 'nav_msgs/msg/Odometry'),
    'ground_truth': (Odometry, 'nav_msgs/msg/Odometry'),
    'cmd_vel': (Twist, 'geometry_msgs/msg/Twist'),
    'collision': (Bool, 'std_msgs/msg/Bool'),
    'episode_stats': (String, 'std_msgs/msg/String'),
}


class RecorderNode(Node):
    """Records :data:`TOPICS` (relative names, so a namespace applies) into one bag."""

    def __init__(self, **kwargs):
        super().__init__('recorder', **kwargs)
        self.declare_parameter('bag_path', 'rvmtd_bag', ParameterDescriptor(
            description='folder of the bag to write; it must not exist yet'))
        self.declare_parameter('topics', list(TOPICS), ParameterDescriptor(
            description='topics to record, among ' + ', '.join(TOPICS)))
        path = str(self.get_parameter('bag_path').value)
        topics = list(self.get_parameter('topics').value)
        unknown = [t for t in topics if t not in TOPICS]
        if unknown:
            raise ValueError(f'parameter topics: unknown {unknown}; known: {list(TOPICS)}')
        if os.path.exists(path):
            raise ValueError(f'parameter bag_path: {path!r} exists; give a new folder, so no '
                             f'recording is overwritten')
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore

        typestore = get_typestore(Stores.ROS2_JAZZY)
        self.writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.path = path
        self.counts = dict.fromkeys(topics, 0)
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        for topic in topics:
            msg_type, type_name = TOPICS[topic]
            conn = self.writer.add_connection(self.resolve_topic_name(topic), type_name,
                                              typestore=typestore)
            self.create_subscription(msg_type, topic,
                                     lambda data, c=conn, t=topic: self._write(c, t, data),
                                     qos, raw=True)
        self.get_logger().info(f'recording {", ".join(topics)} to {path}; waiting for '
                               f'messages')

    def _write(self, conn, topic, data):
        self.writer.write(conn, self.get_clock().now().nanoseconds, data)
        self.counts[topic] += 1

    def close(self):
        if self.writer is not None:
            self.writer.close()
            self.writer = None
            text = f'bag {self.path} closed: {self.counts}'
            if self.context.ok():
                self.get_logger().info(text)
            else:  # after Ctrl-C the ROS logger has no context left to publish with
                print(f'[recorder] {text}', flush=True)


def main(args=None):
    return run_node('recorder', RecorderNode, args, on_exit=RecorderNode.close)


if __name__ == '__main__':
    sys.exit(main())
