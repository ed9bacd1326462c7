"""The ``simulator`` node: a PeopleBot-like robot in world S1, S2 or a user's map.

Run: ``ros2 run rvmtd_ros simulator`` or ``rvmtd-simulator`` (``--ros-args -p lockstep:=true``).

Publishes ``scan`` (LaserScan), ``sonar`` (16 Range messages per cycle, frames
``sonar_<i>``), ``odom`` and ``ground_truth`` (Odometry), ``map`` (OccupancyGrid, transient
local), ``/clock``, ``collision`` (Bool) and ``landmark`` (Marker); subscribes ``cmd_vel``
(Twist, or TwistStamped with ``use_stamped_cmd_vel``) and ``initialpose``; serves
``reset_robot`` (Trigger: a random pose ``reset_clearance`` from obstacles) and ``pause``
(SetBool: true pauses).

Lockstep mode advances one control period per command received and publishes the
resulting observation stamped with the new sim time; free-running mode advances at
``real_time_factor`` times real time. Sim time only moves forward, also across resets.
"""

from __future__ import annotations

import math
import sys
import time

from geometry_msgs.msg import PoseWithCovarianceStamped, Twist, TwistStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan, Range
from sim_bridge import messages as conv
from sim_bridge.maps import MapError
from sim_bridge.params import Param, count, declare, non_negative, positive
from sim_bridge.run_node import run_node
from sim_bridge.sensors import SONAR_PER_PERIOD, LaserSpec, SonarSpec
from sim_bridge.world import START_CLEARANCE, OdometryNoise, World
from sim_bridge.worlds import load_world
from std_msgs.msg import Bool
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker

PARAMS = (
    Param('world', 's1', 's1, s2, or a path to a map/task YAML or a MobileSim .map file'),
    Param('map_resolution', 0.05, 'metres per cell when rasterising a .map file', positive),
    Param('physics_rate', 100.0, 'physics steps per second of sim time', positive),
    Param('control_period', 0.1, 'sim seconds advanced per command in lockstep, and between '
          'sensor publications when free-running', positive),
    Param('real_time_factor', 1.0, 'free-running speed: 1.0 is real time, 10.0 ten times '
          'faster', positive),
    Param('lockstep', False, 'advance one control period per cmd_vel message received'),
    Param('laser_range_max', 8.0, 'laser range in metres (LMS200: up to 32.767)', positive),
    Param('laser_noise_std', 0.0, 'Gaussian laser range noise, metres', non_negative),
    Param('sonar_per_period', SONAR_PER_PERIOD, 'sonar transducers fired per control '
          'period, in ring order (a real ring fires in sequence, about 4 per 100 ms); 16: the '
          'whole ring each period', lambda v: None if count(v) is None and v <= 16
          else 'must be an integer in 1..16'),
    Param('sonar_noise_std', 0.0, 'Gaussian sonar range noise, metres', non_negative),
    Param('odom_noise_distance', 0.0, 'relative odometry error on distance', non_negative),
    Param('odom_noise_angle', 0.0, 'relative odometry error on turned angle', non_negative),
    Param('seed', 0, 'seed of resets and noise; -1 for a random seed'),
    Param('reset_clearance', START_CLEARANCE, 'least distance (m) from the robot centre to '
          'an obstacle at a random reset pose, so the robot can turn and drive off',
          non_negative),
    Param('use_stamped_cmd_vel', False, 'subscribe geometry_msgs/TwistStamped on cmd_vel'),
    Param('watchdog_timeout', 0.5, 'sim seconds without cmd_vel after which the robot stops',
          positive),
    Param('idle_republish', 1.0, 'lockstep: wall seconds between repeats of the last '
          'observation while no command arrives, for subscribers that join late', positive),
)

SENSOR_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
MAP_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


class SimulatorNode(Node):
    """The simulator as a ROS 2 node; all wiring here, the physics in :class:`World`."""

    def __init__(self, **kwargs):
        super().__init__('simulator', **kwargs)
        self.cfg = declare(self, PARAMS, ParameterDescriptor)
        self.add_on_set_parameters_callback(self._refuse_changes)
        cfg = self.cfg
        try:
            self.map, self.task = load_world(str(cfg['world']), cfg['map_resolution'])
        except (MapError, OSError) as exc:
            raise ValueError(f'parameter world: {exc}') from exc
        seed = None if cfg['seed'] == -1 else int(cfg['seed'])
        self.world = World(
            self.map,
            laser=LaserSpec(range_max=cfg['laser_range_max'], noise_std=cfg['laser_noise_std']),
            sonar=SonarSpec(noise_std=cfg['sonar_noise_std']),
            physics_dt=1.0 / cfg['physics_rate'],
            odometry_noise=OdometryNoise(cfg['odom_noise_distance'], cfg['odom_noise_angle']),
            seed=seed)
        self.region = self.task.start_region if self.task else None
        self.start_mask = self.task.start_mask if self.task else None
        self.world.reset(region=self.region, clearance=cfg['reset_clearance'],
                         within=self.start_mask)
        self.paused = False
        self.last_cmd_time = -math.inf
        self.last_obs_wall = time.monotonic()
        self.msgs = conv.ObservationMessages(self.world.laser_spec, self.world.sonar_spec)

        self.pub_scan = self.create_publisher(LaserScan, 'scan', SENSOR_QOS)
        self.pub_sonar = self.create_publisher(Range, 'sonar', QoSProfile(
            depth=16 * 50, reliability=ReliabilityPolicy.RELIABLE))
        self.pub_odom = self.create_publisher(Odometry, 'odom', SENSOR_QOS)
        self.pub_truth = self.create_publisher(Odometry, 'ground_truth', SENSOR_QOS)
        self.pub_collision = self.create_publisher(Bool, 'collision', SENSOR_QOS)
        self.pub_map = self.create_publisher(OccupancyGrid, 'map', MAP_QOS)
        self.pub_marker = self.create_publisher(Marker, 'landmark', MAP_QOS)
        self.pub_clock = self.create_publisher(Clock, '/clock', QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE))
        cmd_type = TwistStamped if cfg['use_stamped_cmd_vel'] else Twist
        self.create_subscription(cmd_type, 'cmd_vel', self._on_cmd, 10)
        self.create_subscription(PoseWithCovarianceStamped, 'initialpose', self._on_pose, 10)
        self.create_service(Trigger, 'reset_robot', self._on_reset)
        self.create_service(SetBool, 'pause', self._on_pause)

        # Sim time starts one control period in, so /clock never reads 0.
        self.world.step(cfg['control_period'])
        self.pub_map.publish(conv.occupancy_grid(self.map, self.world.time))
        if self.task:
            self.pub_marker.publish(conv.landmark_marker(self.task, self.world.time))
        if cfg['lockstep']:
            self.create_timer(cfg['idle_republish'] / 4, self._idle)
        else:
            period = cfg['control_period'] / cfg['real_time_factor']
            self.create_timer(period, self._tick)
        self._publish_observation(collided=False)
        mode = 'lockstep' if cfg['lockstep'] else f'free-running x{cfg["real_time_factor"]}'
        x, y, _ = self.world.pose
        self.get_logger().info(
            f'world {cfg["world"]} ({self.map.width}x{self.map.height} cells), {mode}, '
            f'robot at ({x:.2f}, {y:.2f}); waiting for cmd_vel')

    def _refuse_changes(self, params):
        return SetParametersResult(successful=False,
                                   reason='simulator parameters are read at start-up only')

    # ------------------------------------------------------------------ callbacks
    def _on_cmd(self, msg):
        twist = msg.twist if isinstance(msg, TwistStamped) else msg
        v, w = twist.linear.x, twist.angular.z
        if not (math.isfinite(v) and math.isfinite(w)):
            self.get_logger().warning(f'ignoring cmd_vel with non-finite velocity ({v}, {w})')
            return
        self.world.command(v, w)
        self.last_cmd_time = self.world.time
        if self.cfg['lockstep'] and not self.paused:
            self._advance(self.cfg['control_period'])

    def _on_pose(self, msg):
        p = msg.pose.pose
        pose = (p.position.x, p.position.y, conv.quaternion_yaw(p.orientation))
        try:
            self.world.reset(pose)
        except ValueError as exc:
            self.get_logger().warning(f'ignoring initialpose: {exc}')
            return
        self._publish_observation(collided=False)

    def _on_reset(self, request, response):
        try:
            pose = self.world.reset(region=self.region, clearance=self.cfg['reset_clearance'],
                                    within=self.start_mask)
        except ValueError as exc:
            response.success, response.message = False, str(exc)
            return response
        self.world.step(self.world.physics_dt)  # time moves on, never back
        self._publish_observation(collided=False)
        response.success = True
        response.message = f'robot at ({pose[0]:.3f}, {pose[1]:.3f}, {pose[2]:.3f})'
        return response

    def _on_pause(self, request, response):
        self.paused = bool(request.data)
        if self.paused:
            self.world.command(0.0, 0.0)
        response.success = True
        response.message = 'paused' if self.paused else 'running'
        return response

    def _tick(self):
        if not self.paused:
            self._advance(self.cfg['control_period'])

    def _idle(self):
        if time.monotonic() - self.last_obs_wall > self.cfg['idle_republish']:
            self._republish_observation()

    # ------------------------------------------------------------------ stepping
    def _advance(self, duration):
        if self.world.time - self.last_cmd_time > self.cfg['watchdog_timeout']:
            self.world.command(0.0, 0.0)  # the cmd_vel watchdog
        collided = self.world.step(duration)
        self._publish_observation(collided)

    def _publish_observation(self, collided):
        w, t, msgs = self.world, self.world.time, self.msgs
        fire, ranges = w.fire_sonar(self.cfg['sonar_per_period'])
        self._last_obs = (
            msgs.clock(t), msgs.sonar_ranges(ranges, t, only=fire), msgs.collision(collided),
            msgs.odometry(w.pose, w.vel, t, 'map'), msgs.odometry(w.odom_pose, w.vel, t, 'odom'),
            msgs.laser_scan(w.laser(), t))
        self._republish_observation()

    def _republish_observation(self):
        """Publish the last observation (again: the sonar ring does not fire anew, so a
        subscriber that joins late or missed it sees the same ring order as one that did
        not)."""
        clock, sonar, collided, truth, odom, scan = self._last_obs
        self.pub_clock.publish(clock)
        for m in sonar:
            self.pub_sonar.publish(m)
        self.pub_collision.publish(collided)
        self.pub_truth.publish(truth)
        self.pub_odom.publish(odom)
        self.pub_scan.publish(scan)  # last: a full set
        self.last_obs_wall = time.monotonic()


def main(args=None):
    return run_node('simulator', SimulatorNode, args)


if __name__ == '__main__':
    sys.exit(main())
