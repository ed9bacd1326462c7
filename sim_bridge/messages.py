"""Conversions between the simulator core and ROS 2 messages."""

from __future__ import annotations

import array
import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion
from nav_msgs.msg import OccupancyGrid, Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan, Range
from std_msgs.msg import Bool
from visualization_msgs.msg import Marker


def stamp(t):
    """``builtin_interfaces/Time`` of ``t`` seconds (never negative)."""
    sec, nanosec = _sec_nanosec(t)
    return Time(sec=sec, nanosec=nanosec)


def _sec_nanosec(t):
    return divmod(max(int(round(t * 1e9)), 0), 1_000_000_000)


def _restamp(header, t):
    header.stamp.sec, header.stamp.nanosec = _sec_nanosec(t)


def seconds(msg_stamp):
    return msg_stamp.sec + msg_stamp.nanosec * 1e-9


def yaw_quaternion(yaw):
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def quaternion_yaw(q):
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def laser_scan(ranges, spec, t, frame_id='laser'):
    msg = LaserScan()
    msg.header.stamp = stamp(t)
    msg.header.frame_id = frame_id
    msg.angle_min = float(-spec.fov / 2)
    msg.angle_max = float(spec.fov / 2)
    msg.angle_increment = float(spec.fov / (spec.beams - 1))
    msg.time_increment = 0.0
    msg.scan_time = 0.0
    msg.range_min = float(spec.range_min)
    msg.range_max = float(spec.range_max)
    msg.ranges = array.array('f', np.asarray(ranges, dtype=np.float32).tobytes())
    return msg


def sonar_ranges(ranges, spec, t, frame_prefix='sonar_', only=None):
    """One Range message per transducer; with ``only``, one per transducer index in
    ``only``, ``ranges`` holding those transducers' ranges in the same order."""
    out = []
    index = range(len(ranges)) if only is None else only
    for i, r in zip(index, ranges, strict=True):
        msg = Range()
        msg.header.stamp = stamp(t)
        msg.header.frame_id = f'{frame_prefix}{i}'
        msg.radiation_type = Range.ULTRASOUND
        msg.field_of_view = float(spec.cone)
        msg.min_range = float(spec.range_min)
        msg.max_range = float(spec.range_max)
        msg.range = float(r)
        out.append(msg)
    return out


def odometry(pose, vel, t, frame_id, child_frame_id='base_link'):
    msg = Odometry()
    msg.header.stamp = stamp(t)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose.position.x = float(pose[0])
    msg.pose.pose.position.y = float(pose[1])
    msg.pose.pose.orientation = yaw_quaternion(float(pose[2]))
    msg.twist.twist.linear.x = float(vel[0])
    msg.twist.twist.angular.z = float(vel[1])
    return msg


def occupancy_grid(occ_map, t, frame_id='map'):
    msg = OccupancyGrid()
    msg.header.stamp = stamp(t)
    msg.header.frame_id = frame_id
    msg.info.resolution = float(occ_map.resolution)
    msg.info.width = occ_map.width
    msg.info.height = occ_map.height
    msg.info.origin.position.x = float(occ_map.origin[0])
    msg.info.origin.position.y = float(occ_map.origin[1])
    msg.info.origin.orientation = yaw_quaternion(float(occ_map.origin[2]))
    msg.data = array.array('b', occ_map.data.astype(np.int8).tobytes())
    return msg


def landmark_marker(task, t, frame_id='map'):
    msg = Marker()
    msg.header.stamp = stamp(t)
    msg.header.frame_id = frame_id
    msg.ns = 'landmark'
    msg.id = 0
    msg.type = Marker.CUBE
    msg.action = Marker.ADD
    msg.pose.position.x = float(task.landmark[0])
    msg.pose.position.y = float(task.landmark[1])
    msg.pose.position.z = 0.25
    msg.pose.orientation.w = 1.0
    msg.scale.x = float(task.landmark_size[0])
    msg.scale.y = float(task.landmark_size[1])
    msg.scale.z = 0.5
    msg.color.r, msg.color.g, msg.color.b, msg.color.a = 1.0, 0.5, 0.0, 1.0
    return msg


class ObservationMessages:
    """The messages of one simulator's observations, built once and refilled each control
    period: building a message field by field costs several times more than setting the
    few fields that change, and ``publish`` serialises the message before it returns, so
    reusing it is safe. Each method returns what the matching function above would build.
    """

    def __init__(self, laser_spec, sonar_spec):
        self._scan = laser_scan(np.zeros(laser_spec.beams), laser_spec, 0.0)
        self._sonar = sonar_ranges(np.zeros(len(sonar_spec.bearings_deg)), sonar_spec, 0.0)
        self._odom = {}
        self._clock = Clock(clock=stamp(0.0))
        self._bool = Bool()

    def clock(self, t):
        msg = self._clock
        msg.clock.sec, msg.clock.nanosec = _sec_nanosec(t)
        return msg

    def collision(self, collided):
        msg = self._bool
        msg.data = bool(collided)
        return msg

    def laser_scan(self, ranges, t):
        msg = self._scan
        _restamp(msg.header, t)
        msg.ranges = array.array('f', np.asarray(ranges, dtype=np.float32).tobytes())
        return msg

    def sonar_ranges(self, ranges, t, only=None):
        index = range(len(ranges)) if only is None else only
        out = []
        for i, r in zip(index, ranges, strict=True):
            msg = self._sonar[i]
            _restamp(msg.header, t)
            msg.range = float(r)
            out.append(msg)
        return out

    def odometry(self, pose, vel, t, frame_id):
        msg = self._odom.get(frame_id)
        if msg is None:
            msg = self._odom[frame_id] = odometry(pose, vel, t, frame_id)
            return msg
        _restamp(msg.header, t)
        p = msg.pose.pose
        p.position.x, p.position.y = float(pose[0]), float(pose[1])
        yaw = float(pose[2])
        p.orientation.z, p.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
        msg.twist.twist.linear.x = float(vel[0])
        msg.twist.twist.angular.z = float(vel[1])
        return msg
