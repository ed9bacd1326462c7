"""A bare echo node, the DDS round-trip baseline for bench_sim.py: ping -> pong."""

import rclpy
from rclpy.executors import ExternalShutdownException
from std_msgs.msg import Header


def main():
    rclpy.init()
    node = rclpy.create_node('echo')
    pub = node.create_publisher(Header, 'pong', 10)
    node.create_subscription(Header, 'ping', pub.publish, 10)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
