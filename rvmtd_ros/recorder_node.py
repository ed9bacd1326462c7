"""The ``recorder`` node: writes the episode topics to a rosbag2 bag (MCAP, version 9).

Run: ``ros2 run rvmtd_ros recorder --ros-args -p bag_path:=runs/bag`` or ``rvmtd-recorder``.

Messages are taken serialised (no decode, no re-encode) and written through the
``rosbags`` library, which writes bags Jazzy's ``ros2 bag`` reads. Episode boundaries are
the ``episode_stats`` messages: each closes an episode. Ctrl-C closes the bag cleanly.

Bags are compressed by MCAP chunk (zstd, ``compression:=zstd``, the default): about a
seventh of the uncompressed bytes (``bench/bench_bag.py``). ``topics`` are all but ``sonar`` by
default (``sonar_ring`` carries the same readings). ``profile:=light`` records
neither the sonar nor ``odom`` and only every 5th ``scan`` (``scan_every``), keeping the
trajectory (``ground_truth``), the commands, collisions and episode ends: about a
twentieth. ``ros2 bag info`` and ``rosbags`` read both.

The disk is checked before recording (a probe write of the bag's header, and
``min_free_mb`` of free space) and then every second; when it runs low, or a write fails
(a full disk, a file size limit), the bag is closed so that it stays readable, the node
says so, and it stays up without recording: the rest of the run carries on.
"""

from __future__ import annotations

import errno
import io
import os
import sys

from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import LaserScan, PointCloud2, Range
from sim_bridge.messages import typestore
from sim_bridge.params import Param, count, declare, non_negative, one_of
from sim_bridge.robots import robot_prefixes
from sim_bridge.run_node import run_node
from std_msgs.msg import Bool, String

TOPICS = {
    'scan': (LaserScan, 'sensor_msgs/msg/LaserScan'),
    'sonar_ring': (PointCloud2, 'sensor_msgs/msg/PointCloud2'),
    'sonar': (Range, 'sensor_msgs/msg/Range'),
    'odom': (Odometry, 'nav_msgs/msg/Odometry'),
    'ground_truth': (Odometry, 'nav_msgs/msg/Odometry'),
    'cmd_vel': (Twist, 'geometry_msgs/msg/Twist'),
    'collision': (Bool, 'std_msgs/msg/Bool'),
    'episode_stats': (String, 'std_msgs/msg/String'),
}
#: Logged at the first message recorded (rvmtd-train waits for it before starting the learner).
READY = 'messages are coming in'
#: Space set aside in the bag folder at start-up and freed to close the bag on a full disk
#: (its summary: about 130 bytes per MiB of messages recorded, and ``metadata.yaml``).
RESERVE_NAME = '.space_reserve'
#: Per profile: the topics left out, and the default ``scan_every``.
PROFILES = {'full': ((), 1), 'light': (('sonar_ring', 'sonar', 'odom'), 5)}
#: Recorded unless ``topics`` says otherwise: all but ``sonar``, whose Range messages carry
#: the readings of ``sonar_ring`` again (and which the simulator publishes only while someone
#: subscribes: one DDS message per transducer).
DEFAULT_TOPICS = [t for t in TOPICS if t != 'sonar']

PARAMS = (
    Param('bag_path', 'rvmtd_bag', 'folder of the bag to write; it must not exist yet'),
    Param('topics', DEFAULT_TOPICS, 'topics to record, among ' + ', '.join(TOPICS),
          lambda v: None if all(t in TOPICS for t in v)
          else f'unknown {[t for t in v if t not in TOPICS]}; known: {list(TOPICS)}'),
    Param('profile', 'full', "'full': every topic of topics; 'light': without the sonar "
          'and odom, and the scan every 5th message', one_of(*PROFILES)),
    Param('scan_every', 0, "record every this many-th scan; 0: the profile's (full 1, "
          'light 5)', lambda v: None if isinstance(v, int) and v >= 0
          else 'must be an integer >= 0'),
    Param('compression', 'zstd', "MCAP chunk compression: 'zstd' or 'none'",
          one_of('zstd', 'none')),
    Param('min_free_mb', 50.0, 'stop recording (closing the bag) when the disk has less '
          'free space than this many MB', non_negative),
    Param('reserve_mb', 4.0, 'MB set aside in the bag folder at start-up and freed to close '
          'the bag when a write fails on a full disk', non_negative),
    Param('robots', 1, "robots recorded: each one's topics under robot_<k>/ (one robot at "
          "robot_offset 0: the bare names); episode_stats is the learner's, once", count),
    Param('robot_offset', 0, 'index k of the first robot recorded (robot_<k>/...)',
          lambda v: None if isinstance(v, int) and v >= 0 else 'must be an integer >= 0'),
    Param('bare_names', True, 'one robot at robot_offset 0 uses the bare names; false: '
          'robot_0/...'),
)
#: The topics that are the learner's, not a robot's: recorded once, without a prefix.
SHARED_TOPICS = ('episode_stats',)


def free_mb(path):
    """Free space (MB) for an unprivileged user on the file system holding ``path``."""
    st = os.statvfs(path)
    return st.f_bavail * st.f_frsize / 1e6


class _WholeWrites(io.RawIOBase):
    """An unbuffered file that writes all it is given or raises, and knows where the last
    whole write ended, so a failed write can be cut off the file exactly."""

    def __init__(self, path):
        super().__init__()
        self.fd = os.open(path, os.O_WRONLY)
        self.pos = os.lseek(self.fd, 0, os.SEEK_END)

    def writable(self):
        return True

    def write(self, data):
        view = memoryview(data).cast('B')
        done = 0
        while done < len(view):
            n = os.write(self.fd, view[done:])
            if n == 0:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            done += n
            self.pos += n
        return done

    def tell(self):
        return self.pos

    def cut(self, pos):
        """Drop everything written after ``pos``."""
        os.ftruncate(self.fd, pos)
        self.pos = os.lseek(self.fd, pos, os.SEEK_SET)

    def close(self):
        if not self.closed:
            os.close(self.fd)
        super().close()


class RecorderNode(Node):
    """Records :data:`TOPICS` (relative names, so a namespace applies) into one bag."""

    def __init__(self, **kwargs):
        super().__init__('recorder', **kwargs)
        self.writer = None
        self._reserve = None
        cfg = declare(self, PARAMS, ParameterDescriptor)
        path = str(cfg['bag_path'])
        dropped, scan_every = PROFILES[cfg['profile']]
        topics = [t for t in cfg['topics'] if t not in dropped]
        self.scan_every = cfg['scan_every'] or scan_every
        self.min_free_mb = cfg['min_free_mb']
        self.reserve_bytes = int(cfg['reserve_mb'] * 1e6)
        if os.path.exists(path):
            raise ValueError(f'parameter bag_path: {path!r} exists; give a new folder, so no '
                             f'recording is overwritten')
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer

        store = typestore()
        self.path = path
        prefixes = robot_prefixes(cfg['robots'], cfg['robot_offset'], cfg['bare_names'])
        names = {}  # the name recorded -> its topic in TOPICS
        for prefix in prefixes:
            for t in topics:
                if t not in SHARED_TOPICS:
                    names[prefix + t] = t
        for t in topics:
            if t in SHARED_TOPICS:
                names[t] = t
        self.counts = dict.fromkeys(names, 0)
        self.seen = dict.fromkeys(names, 0)
        self.stopped = None  # why recording stopped early
        self.receiving = False
        self.writer = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
        if cfg['compression'] == 'zstd':
            self.writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._open_and_probe()
        self._conn_ids = {}
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        for topic, kind in names.items():
            msg_type, type_name = TOPICS[kind]
            conn = self.writer.add_connection(self.resolve_topic_name(topic), type_name,
                                              typestore=store)
            self._conn_ids[topic] = conn.id
            self.create_subscription(
                msg_type, topic,
                lambda data, c=conn, t=topic, s=kind == 'scan': self._write(c, t, data, s),
                qos, raw=True)
        self.create_timer(1.0, self._check_disk)
        every = f', every {self.scan_every}th scan' if self.scan_every > 1 else ''
        robots = f' of {len(prefixes)} robots' if len(prefixes) > 1 else ''
        self.get_logger().info(
            f'recording {", ".join(topics)}{robots} to {path} ({cfg["profile"]} profile, '
            f'{cfg["compression"]} compression{every}); waiting for messages')

    def _open_and_probe(self):
        """Open the bag and write its header through to the disk, so an unwritable folder
        or a full disk is found now rather than at the first chunk, an episode later."""
        parent = os.path.dirname(os.path.abspath(self.path))
        try:
            if os.path.isdir(parent) and free_mb(parent) < self.min_free_mb:
                raise OSError(errno.ENOSPC, f'only {free_mb(parent):.0f} MB free, under '
                                            f'min_free_mb {self.min_free_mb:g}')
            self.writer.open()
            storage = self.writer.storage
            storage.bio.flush()
            os.fsync(storage.bio.fileno())
            storage.bio.close()
            storage.bio = _WholeWrites(storage.path)
            self._reserve = os.path.join(self.path, RESERVE_NAME)
            fd = os.open(self._reserve, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            try:
                if self.reserve_bytes:
                    os.posix_fallocate(fd, 0, self.reserve_bytes)
            finally:
                os.close(fd)
        except OSError as exc:
            self.writer = None
            raise ValueError(f'parameter bag_path: cannot write the bag {self.path!r}: '
                             f'{exc.strerror or exc}') from exc

    def _write(self, conn, topic, data, scan=False):
        if self.writer is None:
            return
        self.seen[topic] += 1
        if scan and (self.seen[topic] - 1) % self.scan_every:
            return
        good = self.writer.storage.bio.tell()
        try:
            self.writer.write(conn, self.get_clock().now().nanoseconds, data)
        except OSError as exc:
            self._salvage(good, conn, f'writing failed: {exc.strerror or exc}')
            return
        self.counts[topic] += 1
        if not self.receiving:
            self.receiving = True
            self.get_logger().info(f'{READY} (first on {topic})')

    def _check_disk(self):
        if self.writer is None:
            return
        try:
            free = free_mb(self.path)
        except OSError:
            return
        if free < self.min_free_mb:
            self._stop_recording(f'the disk has only {free:.0f} MB free, under min_free_mb '
                                 f'{self.min_free_mb:g}')

    def _salvage(self, good, conn, why):
        """After a failed write of message ``conn``: cut the partial chunk off the file,
        forget the messages it held, and close the bag with what was written whole."""
        storage = self.writer.storage
        storage.bio.cut(good)
        chunk = storage.chunk
        for cid, msgs in chunk.msgs.items():
            storage.channel_stats[cid] -= len(msgs)  # the failed message included
            self.writer.counts[cid] -= len(msgs) - (cid == conn.id)  # that one not yet
        self.counts = {t: self.writer.counts[cid] for t, cid in self._conn_ids.items()}
        storage.chunk = type(chunk)(2**63 - 1, 0, io.BytesIO(), type(chunk.msgs)(list))
        self._stop_recording(why + '; the messages since the last chunk written are lost')

    def _stop_recording(self, why):
        self.stopped = why
        self.get_logger().error(f'recording stopped: {why}; closing the bag {self.path} so '
                                f'it stays readable; the run carries on without it')
        self.close()

    def close(self):
        if self.writer is None:
            return
        writer, self.writer = self.writer, None
        try:
            if self._reserve:
                os.unlink(self._reserve)  # room for the bag's summary, even on a full disk
        except OSError:
            pass
        try:
            writer.close()
        except OSError as exc:
            self._say(f'bag {self.path}: closing failed ({exc.strerror or exc}); it may be '
                      f'unreadable', error=True)
            return
        self._say(f'bag {self.path} closed: {self.counts}')

    def _say(self, text, error=False):
        if self.context.ok():
            (self.get_logger().error if error else self.get_logger().info)(text)
        else:  # after Ctrl-C the ROS logger has no context left to publish with
            print(f'[recorder] {text}', flush=True)


def main(args=None):
    return run_node('recorder', RecorderNode, args, on_exit=RecorderNode.close)


if __name__ == '__main__':
    sys.exit(main())
