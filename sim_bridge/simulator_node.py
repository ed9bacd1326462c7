"""The ``simulator`` node: a PeopleBot-like robot in world S1, S2 or a user's map.

Run: ``ros2 run rvmtd_ros simulator`` or ``rvmtd-simulator`` (``--ros-args -p lockstep:=true``).

Publishes ``scan`` (LaserScan), ``sonar_ring`` (PointCloud2: the sonar transducers fired
in a control period, one point each, ``sim_bridge.messages.SONAR_RING_FIELDS``), ``sonar``
(the same readings as one Range message per transducer, frames ``sonar_<i>``, while anyone
subscribes), ``odom`` and ``ground_truth`` (Odometry), ``map`` (OccupancyGrid, transient
local), ``/clock``, ``collision`` (Bool) and ``landmark`` (Marker); subscribes ``cmd_vel``
(Twist, or TwistStamped with ``use_stamped_cmd_vel``) and ``initialpose``; serves
``reset_robot`` (Trigger: a random pose ``reset_clearance`` from obstacles) and ``pause``
(SetBool: true pauses).

Lockstep mode advances one control period per command received and publishes the
resulting observation stamped with the new sim time; free-running mode advances at
``real_time_factor`` times real time. Sim time only moves forward, also across resets.

With ``robots`` > 1 it hosts that many robots, each in a world of its own (the
single-robot task; they do not see each other), with the topics and services above under
``robot_<k>/`` (``robot_0/scan``, ``robot_0/cmd_vel``, ``robot_0/reset_robot``, ...);
``robot_offset`` numbers them on from another process's, and ``publish_clock:=false``
leaves ``/clock`` to another process. In lockstep each robot's world advances one period
per command of that robot, whatever the others do (per-robot lockstep: no robot waits for
another's learner round trip), so the robots' sim times drift apart: each robot's messages
are stamped with its own world's time, and ``/clock`` is the newest time any robot has
reached (monotonic; every message is stamped at or before it, as data that took time to
arrive). With ``shared_world`` the process's robots share one world instead, where they
are obstacles to each other (in contact, to the laser and sonar, and at resets); in
lockstep a period then steps the one world once all its robots have commanded, and one
silent for ``stall_timeout`` wall seconds no longer holds the others.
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
from sensor_msgs.msg import LaserScan, PointCloud2, Range
from sim_bridge import messages as conv
from sim_bridge.maps import MapError
from sim_bridge.params import Param, count, declare, non_negative, positive
from sim_bridge.robots import LockstepBarrier, robot_prefixes, robot_seed
from sim_bridge.run_node import run_node
from sim_bridge.sensors import SONAR_PER_PERIOD, LaserSpec, SonarSpec
from sim_bridge.world import START_CLEARANCE, OdometryNoise, SharedWorld, World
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
    Param('reset_ring', True, 'a reset (reset_robot, initialpose) fires the whole sonar '
          'ring, as a robot placed at rest has read it before it moves, so that the first '
          "step's action mask sees behind it; false: only the next sonar_per_period"),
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
    Param('robots', 1, 'robots hosted, each with its own topics under robot_<k>/ (one robot '
          'at robot_offset 0: the bare names) and a world of its own unless shared_world',
          count),
    Param('robot_offset', 0, 'index k of the first robot hosted (robot_<k>/...), so that '
          'several simulator processes host disjoint robots',
          lambda v: None if isinstance(v, int) and v >= 0 else 'must be an integer >= 0'),
    Param('bare_names', True, 'one robot at robot_offset 0 uses the bare names (scan, '
          'cmd_vel, ...); false: robot_0/... (the first of several processes)'),
    Param('publish_clock', True, 'publish /clock (with several simulator processes, only '
          'one should)'),
    Param('stall_timeout', 5.0, 'lockstep in a shared world: wall seconds after a '
          "robot's last command for which the others wait for it; then it is stepped with "
          'them, its watchdog stopping it, until it commands again (robots in worlds of '
          'their own never wait for each other)', positive),
    Param('shared_world', False, "all this process's robots in one world, where they are "
          'obstacles to each other: discs of their circumscribed radius in contact (a '
          'collision for each robot in it), to the laser and sonar, and at resets'),
)

SENSOR_QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
MAP_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)


class _Robot:
    """One hosted robot: its world, its reused messages and publishers, its command
    bookkeeping (the simulator node's; the physics is :class:`World`'s)."""

    def __init__(self, slot, index, prefix, world):
        self.slot = slot  # position among the process's robots
        self.index = index  # k of robot_<k>
        self.prefix = prefix
        self.name = prefix.rstrip('/') or 'robot'
        self.world = world
        self.msgs = conv.ObservationMessages(world.laser_spec, world.sonar_spec)
        self.last_cmd_time = -math.inf
        self.last_obs = None
        self.last_obs_time = None  # its sim time
        self.last_obs_wall = time.monotonic()
        self.reset_pending = False  # reset, its observation not published yet


class SimulatorNode(Node):
    """The simulator as a ROS 2 node; all wiring here, the physics in :class:`World`.

    With ``robots`` > 1 each robot has a world of its own (the single-robot task, seeded
    per robot), or with ``shared_world`` a place in one :class:`SharedWorld`, and its own
    topics and services under ``robot_<k>/``; ``map``, ``landmark``, ``pause`` and
    ``/clock`` are the process's.

    In lockstep, robots in worlds of their own are each stepped as a lone robot is: a
    command advances its robot's world one control period and publishes that robot's
    observation, and a reset steps it 10 ms and is published once the service has answered.
    Their sim times drift apart (one robot's learner round trip, or resets, do not hold the
    others), so each robot's messages carry its own world's time and ``/clock`` carries the
    newest of them: it never goes back, a silent robot does not stop it, and no message is
    stamped after it. A learner reads each robot's time from that robot's messages.

    In a shared world a control period advances every robot once each has commanded
    (:class:`~sim_bridge.robots.LockstepBarrier`), each robot's observation published as
    soon as it is stepped, and a reset takes effect at once but is observed at the next
    period, so that the one world keeps one sim time. Free-running, every robot advances
    at each tick: one sim time for all.
    """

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
        self.region = self.task.start_region if self.task else None
        self.start_mask = self.task.start_mask if self.task else None
        self.robots = []
        caster = None
        prefixes = robot_prefixes(cfg['robots'], cfg['robot_offset'], cfg['bare_names'])
        indices = [cfg['robot_offset'] + slot for slot in range(len(prefixes))]
        world_kwargs = dict(
            laser=LaserSpec(range_max=cfg['laser_range_max'], noise_std=cfg['laser_noise_std']),
            sonar=SonarSpec(noise_std=cfg['sonar_noise_std']),
            physics_dt=1.0 / cfg['physics_rate'],
            odometry_noise=OdometryNoise(cfg['odom_noise_distance'], cfg['odom_noise_angle']),
            reset_ring=cfg['reset_ring'])
        # one world the robots share (they are obstacles to each other), or one world each
        self.shared = SharedWorld(
            self.map, len(prefixes), seeds=[robot_seed(seed, k) for k in indices],
            **world_kwargs) if cfg['shared_world'] else None
        for slot, prefix in enumerate(prefixes):
            index = indices[slot]
            if self.shared is not None:
                world = self.shared.worlds[slot]
            else:
                world = World(self.map, seed=robot_seed(seed, index), caster=caster,
                              **world_kwargs)
                caster = world.caster
            try:
                world.reset(region=self.region, clearance=cfg['reset_clearance'],
                            within=self.start_mask)
            except ValueError as exc:
                if self.shared is None:
                    raise
                raise ValueError(f'shared_world: no start pose for {prefix.rstrip("/")} '
                                 f'beside the others: {exc}') from exc
            self.robots.append(_Robot(slot, index, prefix, world))
        self.world = self.robots[0].world
        self.paused = False
        # lockstep in worlds of their own: each robot's period its own (no barrier)
        self.per_robot = bool(cfg['lockstep']) and self.shared is None
        self.barrier = (LockstepBarrier(len(self.robots), cfg['stall_timeout'],
                                        time.monotonic())
                        if cfg['lockstep'] and len(self.robots) > 1 and not self.per_robot
                        else None)
        self._clock_time = -math.inf  # the sim time /clock last carried
        self._stalled = []
        self._after_reset = self.create_timer(1e-4, self._after_reset_answer)
        self._after_reset.cancel()

        sonar_qos = QoSProfile(depth=16 * 50, reliability=ReliabilityPolicy.RELIABLE)
        cmd_type = TwistStamped if cfg['use_stamped_cmd_vel'] else Twist
        for r in self.robots:
            p = r.prefix
            r.pub_scan = self.create_publisher(LaserScan, p + 'scan', SENSOR_QOS)
            r.pub_sonar = self.create_publisher(Range, p + 'sonar', sonar_qos)
            r.pub_ring = self.create_publisher(PointCloud2, p + 'sonar_ring', QoSProfile(
                depth=50, reliability=ReliabilityPolicy.RELIABLE))
            r.pub_odom = self.create_publisher(Odometry, p + 'odom', SENSOR_QOS)
            r.pub_truth = self.create_publisher(Odometry, p + 'ground_truth', SENSOR_QOS)
            r.pub_collision = self.create_publisher(Bool, p + 'collision', SENSOR_QOS)
        self.pub_map = self.create_publisher(OccupancyGrid, 'map', MAP_QOS)
        self.pub_marker = self.create_publisher(Marker, 'landmark', MAP_QOS)
        self.pub_clock = self.create_publisher(Clock, '/clock', QoSProfile(
            depth=10, reliability=ReliabilityPolicy.RELIABLE)) if cfg['publish_clock'] else None
        for r in self.robots:
            p = r.prefix
            self.create_subscription(cmd_type, p + 'cmd_vel',
                                     lambda msg, r=r: self._on_cmd(r, msg), 10)
            self.create_subscription(PoseWithCovarianceStamped, p + 'initialpose',
                                     lambda msg, r=r: self._on_pose(r, msg), 10)
            self.create_service(Trigger, p + 'reset_robot',
                                lambda req, res, r=r: self._on_reset(r, req, res))
        self.create_service(SetBool, 'pause', self._on_pause)

        # Sim time starts one control period in, so /clock never reads 0.
        self._step_all(cfg['control_period'])
        self.pub_map.publish(conv.occupancy_grid(self.map, self.world.time))
        if self.task:
            self.pub_marker.publish(conv.landmark_marker(self.task, self.world.time))
        if cfg['lockstep']:
            wait = cfg['idle_republish'] if self.barrier is None else min(
                cfg['idle_republish'], cfg['stall_timeout'])
            self.create_timer(wait / 4, self._idle)
        else:
            period = cfg['control_period'] / cfg['real_time_factor']
            self.create_timer(period, self._tick)
        for r in self.robots:
            self._publish_observation(r, collided=False)
        mode = 'lockstep' if cfg['lockstep'] else f'free-running x{cfg["real_time_factor"]}'
        if len(self.robots) == 1:
            x, y, _ = self.world.pose
            where = f'robot at ({x:.2f}, {y:.2f})'
        else:
            where = (f'{len(self.robots)} robots ({self.robots[0].name} .. '
                     f'{self.robots[-1].name}), '
                     + ('in one shared world' if self.shared is not None
                        else 'each in a world of its own'))
        self.get_logger().info(
            f'world {cfg["world"]} ({self.map.width}x{self.map.height} cells), {mode}, '
            f'{where}; waiting for cmd_vel')

    def _refuse_changes(self, params):
        return SetParametersResult(successful=False,
                                   reason='simulator parameters are read at start-up only')

    # ------------------------------------------------------------------ callbacks
    def _on_cmd(self, robot, msg):
        twist = msg.twist if isinstance(msg, TwistStamped) else msg
        v, w = twist.linear.x, twist.angular.z
        if not (math.isfinite(v) and math.isfinite(w)):
            self.get_logger().warning(f'ignoring cmd_vel with non-finite velocity ({v}, {w})')
            return
        robot.world.command(v, w)
        robot.last_cmd_time = robot.world.time
        if not self.cfg['lockstep'] or self.paused:
            return
        if self.per_robot:
            self._advance_robot(robot, self.cfg['control_period'])
        elif self.barrier is None:
            self._advance(self.cfg['control_period'])
        elif self.barrier.command(robot.slot, time.monotonic()):
            self._period()

    def _on_pose(self, robot, msg):
        p = msg.pose.pose
        pose = (p.position.x, p.position.y, conv.quaternion_yaw(p.orientation))
        try:
            robot.world.reset(pose)
        except ValueError as exc:
            self.get_logger().warning(f'ignoring initialpose: {exc}')
            return
        robot.reset_pending = False
        self._publish_observation(robot, collided=False)

    def _on_reset(self, robot, request, response):
        try:
            pose = robot.world.reset(region=self.region, clearance=self.cfg['reset_clearance'],
                                     within=self.start_mask)
        except ValueError as exc:
            response.success, response.message = False, str(exc)
            return response
        if len(self.robots) == 1 or self.per_robot:
            robot.world.step(robot.world.physics_dt)  # time moves on, never back
            self._observe(robot, collided=False)
            # published once this answer is out, so that a client that waits for the answer
            # and then for the new pose does not see the pose go by first (it would wait
            # for the next repeat); a period stepped meanwhile publishes its own
            robot.reset_pending = True
            self._after_reset.reset()
        else:
            # observed at the next period, which steps every world alike: one sim time
            robot.reset_pending = True
            if self.barrier is not None and not self.paused:
                self.barrier.ready(robot.slot, time.monotonic())
                if self.barrier.due(time.monotonic()):
                    self._after_reset.reset()  # once this answer is out: the observation
                    # follows it
        response.success = True
        response.message = f'robot at ({pose[0]:.3f}, {pose[1]:.3f}, {pose[2]:.3f})'
        return response

    def _after_reset_answer(self):
        self._after_reset.cancel()
        if self.barrier is None:
            for r in self.robots:
                if r.reset_pending:
                    r.reset_pending = False
                    self._republish_observation(r)
        elif self.barrier.due(time.monotonic()) and not self.paused:
            self._period()

    def _on_pause(self, request, response):
        self.paused = bool(request.data)
        if self.paused:
            for r in self.robots:
                r.world.command(0.0, 0.0)
        response.success = True
        response.message = 'paused' if self.paused else 'running'
        return response

    def _tick(self):
        if not self.paused:
            self._advance(self.cfg['control_period'])

    def _idle(self):
        now = time.monotonic()
        if self.barrier is not None and not self.paused:
            stalled = self.barrier.stalled(now)
            if stalled != self._stalled:
                names = ', '.join(self.robots[i].name for i in stalled) or 'none'
                self.get_logger().info(f'robots without a command for '
                                       f'{self.cfg["stall_timeout"]:.1f} s, no longer waited '
                                       f'for: {names}')
                self._stalled = stalled
            if self.barrier.due(now):
                self._period()
                return
        for r in self.robots:
            if now - r.last_obs_wall > self.cfg['idle_republish'] and not r.reset_pending:
                self._republish_observation(r)

    # ------------------------------------------------------------------ stepping
    def _period(self):
        """A lockstep period of every robot (several robots: the barrier is due)."""
        self.barrier.advance()
        self._advance(self.cfg['control_period'])

    def _advance(self, duration):
        if self.shared is not None:  # one world: stepped once, then every observation
            for r in self.robots:
                self._watchdog(r)
            for r, collided in zip(self.robots, self.shared.step(duration)):
                r.reset_pending = False
                self._publish_observation(r, collided)
            return
        for r in self.robots:  # each observation out as soon as it is there
            self._advance_robot(r, duration)

    def _advance_robot(self, robot, duration):
        """A lockstep period of one robot in a world of its own."""
        self._watchdog(robot)
        collided = robot.world.step(duration)
        robot.reset_pending = False
        self._publish_observation(robot, collided)

    def _watchdog(self, robot):
        """Stop a robot whose commands stopped for the cmd_vel watchdog's timeout."""
        w = robot.world
        if w.time - robot.last_cmd_time > self.cfg['watchdog_timeout']:
            w.command(0.0, 0.0)

    def _step_all(self, duration):
        """Step every robot's world (the shared one once) without publishing."""
        if self.shared is not None:
            self.shared.step(duration)
        else:
            for r in self.robots:
                r.world.step(duration)

    def _publish_observation(self, robot, collided):
        self._observe(robot, collided)
        self._republish_observation(robot, repeat=False)

    def _observe(self, robot, collided):
        """Take the robot's observation now (the sonar ring fires) without publishing it."""
        w, msgs = robot.world, robot.msgs
        t = w.time
        fire, ranges = w.fire_sonar(self.cfg['sonar_per_period'])  # after a reset: the ring
        robot.last_obs_time = t
        robot.last_obs = (
            msgs.clock(t), (fire, ranges, msgs.sonar_ring(ranges, t, only=fire)),
            msgs.collision(collided),
            msgs.odometry(w.pose, w.vel, t, 'map'), msgs.odometry(w.odom_pose, w.vel, t, 'odom'),
            msgs.laser_scan(w.laser(), t))

    def _republish_observation(self, robot, repeat=True):
        """Publish the robot's last observation (again: the sonar ring does not fire anew, so
        a subscriber that joins late or missed it sees the same ring order as one that did
        not). The first observation at a sim time newer than ``/clock``'s carries the clock
        (robots in step: the first robot's), and so does a repeat of one at that time."""
        clock, (fire, ranges, ring), collided, truth, odom, scan = robot.last_obs
        t = robot.last_obs_time
        if self.pub_clock is not None and (t > self._clock_time
                                           or repeat and t == self._clock_time):
            self._clock_time = t
            self.pub_clock.publish(clock)
        robot.pub_ring.publish(ring)
        if robot.pub_sonar.get_subscription_count():  # each Range a DDS message of its own
            for m in robot.msgs.sonar_ranges(ranges, t, only=fire):
                robot.pub_sonar.publish(m)
        robot.pub_collision.publish(collided)
        robot.pub_truth.publish(truth)
        robot.pub_odom.publish(odom)
        robot.pub_scan.publish(scan)  # last: a full set
        robot.last_obs_wall = time.monotonic()


def main(args=None):
    return run_node('simulator', SimulatorNode, args)


if __name__ == '__main__':
    sys.exit(main())
