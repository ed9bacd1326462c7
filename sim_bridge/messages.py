"""Conversions between the simulator core and ROS 2 messages."""

from __future__ import annotations

import array
import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion
from nav_msgs.msg import OccupancyGrid, Odometry
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan, PointCloud2, PointField, Range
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


#: The point layout of ``sonar_ring`` (PointCloud2, little-endian): the echo's ``x, y, z``
#: in the robot's frame (NaN without an echo), the transducer's ``range`` reading (REP 117,
#: as its Range message carries it) and its index in the ring, ``ring`` (as Velodyne
#: clouds number their lasers), 2 bytes of padding.
SONAR_RING_FIELDS = (('x', 0, PointField.FLOAT32), ('y', 4, PointField.FLOAT32),
                     ('z', 8, PointField.FLOAT32), ('range', 12, PointField.FLOAT32),
                     ('ring', 16, PointField.UINT16))
SONAR_RING_POINT_STEP = 20
_RING_DTYPE = np.dtype({'names': ['x', 'y', 'z', 'range', 'ring'],
                        'formats': ['<f4', '<f4', '<f4', '<f4', '<u2'],
                        'offsets': [0, 4, 8, 12, 16], 'itemsize': SONAR_RING_POINT_STEP})
_POINT_FORMATS = {PointField.INT8: 'i1', PointField.UINT8: 'u1', PointField.INT16: 'i2',
                  PointField.UINT16: 'u2', PointField.INT32: 'i4', PointField.UINT32: 'u4',
                  PointField.FLOAT32: 'f4', PointField.FLOAT64: 'f8'}


def _ring_data(ranges, spec, only):
    index = np.arange(len(ranges)) if only is None else np.asarray(only, dtype=int)
    r = np.asarray(ranges, dtype=float)
    bearings = np.radians(np.asarray(spec.bearings_deg, dtype=float))[index]
    reach = np.where(np.isfinite(r) & (r >= 0), spec.ring_radius + r, np.nan)
    points = np.zeros(index.size, dtype=_RING_DTYPE)
    points['x'], points['y'] = reach * np.cos(bearings), reach * np.sin(bearings)
    points['z'] = np.where(np.isnan(reach), np.nan, 0.0)
    points['range'], points['ring'] = r, index
    return array.array('B', points.tobytes()), index.size


def sonar_ring(ranges, spec, t, only=None, frame_id='base_link'):
    """The sonar readings taken at ``t`` in one PointCloud2 (``SONAR_RING_FIELDS``): one
    point per transducer, or per transducer index in ``only`` (``ranges`` holding those
    transducers' ranges in the same order). One message instead of one Range message per
    transducer: a node takes each period's readings at the cost of one DDS message."""
    msg = PointCloud2()
    msg.header.stamp = stamp(t)
    msg.header.frame_id = frame_id
    msg.fields = [PointField(name=n, offset=o, datatype=d, count=1)
                  for n, o, d in SONAR_RING_FIELDS]
    msg.is_bigendian = False
    msg.point_step = SONAR_RING_POINT_STEP
    msg.is_dense = False
    msg.data, n = _ring_data(ranges, spec, only)
    msg.height, msg.width, msg.row_step = 1, n, n * SONAR_RING_POINT_STEP
    return msg


def sonar_ring_readings(msg):
    """``(ring indices (int array), ranges (float array))`` of a PointCloud2 with the
    fields ``ring`` (an integer) and ``range`` (a float), whatever its other fields and
    their layout, from rclpy's message or a decoded one (:func:`cdr_decoder`).

    :raises ValueError: naming the field or size that does not fit.
    """
    fields = {f.name: f for f in msg.fields}
    formats, ends = [], []
    for name, kinds, kind in (('ring', 'iu', 'integer'), ('range', 'f', 'float')):
        f = fields.get(name)
        code = None if f is None else _POINT_FORMATS.get(int(f.datatype))
        if code is None or code[0] not in kinds or int(f.count) != 1:
            raise ValueError(f'a sonar ring cloud needs a one-value {kind} field {name!r}; '
                             f'fields: {sorted(fields)}')
        formats.append(('>' if msg.is_bigendian else '<') + code)
        ends.append(int(f.offset) + np.dtype(code).itemsize)
    n, step = int(msg.width) * int(msg.height), int(msg.point_step)
    if n == 0:
        return np.zeros(0, dtype=int), np.zeros(0)
    data = np.frombuffer(msg.data, dtype=np.uint8)
    if step < max(ends):
        raise ValueError(f'a sonar ring cloud with points of {step} bytes cannot hold its '
                         f'fields ring and range (they end at byte {max(ends)})')
    if data.size < (n - 1) * step + max(ends):
        raise ValueError(f'a sonar ring cloud of {n} points of {step} bytes has only '
                         f'{data.size} bytes of data')
    layout = np.dtype({'names': ['ring', 'range'], 'formats': formats,
                       'offsets': [int(fields['ring'].offset), int(fields['range'].offset)],
                       'itemsize': step})
    points = np.ndarray((n,), dtype=layout, buffer=data.data, strides=(step,))
    return points['ring'].astype(int), points['range'].astype(float)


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
        self._sonar_spec = sonar_spec
        self._ring = sonar_ring(np.zeros(0), sonar_spec, 0.0, only=[])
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

    def sonar_ring(self, ranges, t, only=None):
        msg = self._ring
        _restamp(msg.header, t)
        msg.data, n = _ring_data(ranges, self._sonar_spec, only)
        msg.width, msg.row_step = n, n * SONAR_RING_POINT_STEP
        return msg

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


_TYPESTORE = None


def typestore():
    """rosbags' Jazzy type store (message definitions for its bag writer and decoder),
    built once per process."""
    global _TYPESTORE
    if _TYPESTORE is None:
        from rosbags.typesys import Stores, get_typestore
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


def ros_type_name(msg_type):
    """``'sensor_msgs/msg/LaserScan'`` of the message class ``LaserScan``."""
    return f'{msg_type.__module__.split(".", 1)[0]}/msg/{msg_type.__name__}'


def cdr_decoder(msg_type):
    """A function from a serialized ``msg_type`` message (the CDR bytes a ``raw=True``
    subscription delivers) to an object with the message's fields, nested as the message
    nests them (arrays as numpy arrays). rosbags' generated decoder builds it in a quarter to a
    third of the time rclpy takes to build the message class (an ``Odometry`` 15 us against 60, a
    ``Range`` 4.5 against 14.5): a node that takes several sensor messages per control
    period spends that time on every one. Bytes that do not decode as ``msg_type`` raise
    ``ValueError``."""
    store = typestore()
    name = ros_type_name(msg_type)
    deserialize = store.deserialize_cdr
    store.types[name]  # an unknown type fails here, not at the first message

    def decode(data):
        try:
            return deserialize(data, name)
        except Exception as exc:  # struct.error, IndexError, AssertionError on bad bytes
            raise ValueError(f'{len(data)} bytes do not decode as {name}: {exc}') from exc

    return decode
