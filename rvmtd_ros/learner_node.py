"""The ``learner`` node: learns to reach the landmark over ROS 2 with RVMTD or GPTD.

Run: ``ros2 run rvmtd_ros learner`` or ``rvmtd-learner`` (``--ros-args -p method:=gptd``).

It subscribes ``scan``, ``sonar_ring`` (or, with ``sonar_input:=range``, ``sonar``) and
``odom`` / ``ground_truth`` (sensor-data QoS),
publishes ``cmd_vel`` and ``episode_stats`` (std_msgs/String, one JSON object per episode),
and calls the simulator's reset service between episodes. Each observation (a scan, with
the latest pose and sonar) drives the heading controller one control period, so it works
against a lockstep simulator (one command per observation) and a free-running one alike.
With ``action_mask`` (default) each step's heading is chosen among those the scan and the
recent sonar readings show clear for the whole step (``rvmtd_ros.task.blocked_headings``).
The model is saved atomically every ``checkpoint_every`` episodes and on shutdown, and an
existing model file is resumed on start (episode count, dictionary, weights, exploration
state, RNG), so a killed learner loses at most the episode in progress.

With ``robots`` > 1 it drives that many robots (topics and services under ``robot_<k>/``),
each running its own episodes, every transition going into the one model; results rows
carry the ``robot``, episodes are numbered in the order they end, and the checkpoint keeps
each robot's count.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time

import numpy as np
from geometry_msgs.msg import Point, Twist, TwistStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from rvmtd_core import config
from rvmtd_core.control import EpsilonSchedule
from rvmtd_core.gptd import GPTDConfig
from rvmtd_core.kernels import GaussianKernel, StateActionKernel
from rvmtd_core.learner import SharedLearner
from rvmtd_core.persistence import load_model, model_snapshot, save_snapshot
from rvmtd_core.presets import METHODS, default_epsilon, make_learner
from rvmtd_core.results import append_result, read_results_strict, write_results
from rvmtd_core.rvmtd import RVMTDConfig
from rvmtd_ros.agent import CompassStepper, EpisodeCount, NavigationAgent
from rvmtd_ros.experiment import (
    NAV_ACTION_SHIFT,
    NAV_ACTION_SIMILARITIES,
    NAV_EXPLORE_GOAL,
    NAV_OPTIMISTIC_VALUE,
    NAV_STATE_VARIANCE,
    nav_kernel_parts,
    nav_learner_configs,
)
from rvmtd_ros.scan_check import ScanCheck
from rvmtd_ros.task import NavigationConfig, NavigationTask, heading_angle
from sensor_msgs.msg import LaserScan, PointCloud2, Range
from sim_bridge.maps import MapError
from sim_bridge.messages import cdr_decoder, quaternion_yaw, seconds, sonar_ring_readings
from sim_bridge.params import (
    Param,
    config_params,
    count,
    declare,
    non_negative,
    one_of,
    positive,
    unit_interval,
)
from sim_bridge.robots import robot_prefixes
from sim_bridge.run_node import run_node
from sim_bridge.worlds import load_world
from std_msgs.msg import String
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker, MarkerArray

_RVMTD, _GPTD = nav_learner_configs()
#: The learner options that are node parameters (RVMTD's; ``sigma`` GPTD's).
LEARNER_PARAMS = ('nu', 'gamma', 'targets', 'lam', 'forget', 'cut_forget', 'refit_every',
                  'novelty', 'novelty_cell', 'optimistic_cut', 'cut_refit', 'greedy_models',
                  'reward_floor', 'floor_cell', 'explore_values', 'explore_cell',
                  'explore_goal_bound', 'greedy_values', 'greedy_kernel', 'greedy_focus',
                  'greedy_step', 'greedy_goal_step', 'explore_goals', 'explore_share',
                  'exploit_values',
                  'guard_training')

PARAMS = (
    Param('method', 'rvmtd', 'learner: rvmtd, rvmtd-paper or gptd', one_of(*METHODS)),
    Param('state_variance', NAV_STATE_VARIANCE, 'Gaussian state-kernel variance (m^2), '
          'paper: 1', positive),
    Param('action_kernel', [float(v) for v in NAV_ACTION_SIMILARITIES], 'similarity of two '
          'compass headings 0, 45, 90, 135 and 180 degrees apart (paper: 1, 0.6, 0.3, 0, 0); '
          'it must make a positive semi-definite kernel', lambda v: None if len(v) == 5 and all(
              isinstance(x, float) and math.isfinite(x) for x in v)
          else 'must be 5 finite numbers'),
    Param('action_shift', float(NAV_ACTION_SHIFT), 'metres along its heading the state '
          'kernel moves each pair before comparing (a kernel over where the steps lead); '
          "0: the paper's product kernel", non_negative),
    Param('epsilon', float('nan'), 'initial exploration rate; NaN: 0 for rvmtd (its '
          'optimism explores), 0.1 for the others, as rvmtd-experiment',
          lambda v: None if isinstance(v, float) and math.isnan(v) else unit_interval(v)),
    Param('epsilon_decay', EpsilonSchedule.decay, 'exploration decay per episode',
          unit_interval),
    Param('episodes', 300, 'episodes to run; the node exits after the last', count),
    Param('world', 's1', 'task: s1, s2 or a task YAML (landmark, goal radius)'),
    Param('goal_x', float('nan'), "goal x in the map frame; NaN takes the task file's"),
    Param('goal_y', float('nan'), "goal y in the map frame; NaN takes the task file's"),
    Param('goal_radius', 0.0, "goal radius (m); 0 takes the task file's"),
    Param('explore_goal_known', NAV_EXPLORE_GOAL, 'with explore_goal_bound: until the goal '
          'is first reached, the untried pairs are bounded by the straight-line steps to the '
          'goal (goal_x, goal_y, goal_radius), so that the robot explores towards it (the '
          'learner option explore_goal); false: no bound before the first goal'),
    Param('mode', 'train', 'train, or evaluate a saved model greedily without learning',
          one_of('train', 'evaluate')),
    Param('model_path', '', 'model file to resume from and save to; empty: none'),
    Param('results_path', '', 'CSV file to append one row per episode to; empty: none'),
    Param('checkpoint_every', 1, 'save the model every this many episodes', count),
    Param('seed', 0, 'seed of exploration and tie-breaking'),
    Param('use_stamped_cmd_vel', False, 'publish geometry_msgs/TwistStamped on cmd_vel'),
    Param('reset_service', 'reset_robot', 'Trigger service called between episodes; empty: '
          'the next episode starts where the robot is'),
    Param('sensor_timeout', 2.0, 'wall seconds without a scan before the robot is stopped '
          'and the node says what it waits for', positive),
    Param('sonar_input', 'ring', "the sonar readings: 'ring', a sensor_msgs/PointCloud2 on "
          "sonar_ring with fields ring (transducer index) and range, one message per control "
          "period; 'range', one sensor_msgs/Range per transducer on sonar (frames sonar_<i>)",
          one_of('ring', 'range')),
    Param('robots', 1, 'robots driven, each with its own episodes, all feeding the one model; '
          'their topics and services under robot_<k>/ (one robot at robot_offset 0: the '
          'bare names)', count),
    Param('robot_offset', 0, 'index k of the first robot driven (robot_<k>/...)',
          lambda v: None if isinstance(v, int) and v >= 0 else 'must be an integer >= 0'),
    Param('bare_names', True, 'one robot at robot_offset 0 uses the bare names (scan, '
          'cmd_vel, ...); false: robot_0/... (the first of several processes)'),
) + config_params(RVMTDConfig, _RVMTD, only=LEARNER_PARAMS) + config_params(
    GPTDConfig, _GPTD, only=('sigma',)) + config_params(NavigationConfig)


class _Link:
    """One robot the node drives: its agent, topics, sensor state and reset bookkeeping."""

    def __init__(self, index, prefix, agent):
        self.index = index  # k of robot_<k>
        self.prefix = prefix
        self.agent = agent
        self.say = f'{prefix.rstrip("/")}: ' if prefix else ''  # log lines name the robot
        self.pose = None
        self.pose_stamp = None
        self.scan_check = ScanCheck()
        self.scan_publishers = 0
        self.last_scan_wall = None
        self.stalled = False
        self.waiting_reset = False
        self.reset_future = None
        self.reset_sent_at = None
        self.idle = False  # no episode left for it to run
        self.learn_due = False  # its last observation's learning is still to do

    @property
    def busy(self):
        """In an episode, or about to start one."""
        return self.agent.in_episode or self.waiting_reset


class LearnerNode(Node):
    """On-policy navigation learning over ROS topics; the logic lives in the ROS-free parts.

    With ``robots`` > 1 it drives that many robots at once, each with its own
    :class:`NavigationAgent` (episodes, heading controller, sensor readings, topics) and all
    of them feeding one learner (:class:`~rvmtd_core.learner.SharedLearner`); episodes are
    numbered in the order they end, over all robots, and a robot whose sensors go silent is
    stopped and waited for while the others go on.
    """

    def __init__(self, **kwargs):
        super().__init__('learner', **kwargs)
        self.cfg = cfg = declare(self, PARAMS, ParameterDescriptor)
        self.add_on_set_parameters_callback(
            lambda ps: SetParametersResult(successful=False, reason='read at start-up only'))
        goal_given = math.isfinite(cfg['goal_x']) and math.isfinite(cfg['goal_y'])
        try:
            occ, task = load_world(str(cfg['world']), need_task=not goal_given)
        except (MapError, OSError) as exc:
            raise ValueError(f'parameter world: {exc}') from exc
        goal = (cfg['goal_x'], cfg['goal_y']) if goal_given else task.goal
        radius = cfg['goal_radius'] or (task.goal_radius if task else 1.0)
        self.nav = NavigationConfig(**{k: cfg[k] for k in config.names(NavigationConfig)})
        try:
            self.task = NavigationTask(tuple(goal), radius, self.nav.max_steps)
        except ValueError as exc:
            raise ValueError(f'parameters goal_x/goal_y/goal_radius: {exc}') from exc
        prefixes = robot_prefixes(cfg['robots'], cfg['robot_offset'], cfg['bare_names'])

        self.rng = np.random.default_rng(cfg['seed'])
        self.learner = None
        self._snapshot = None
        self._snapshot_saved = True
        self._unwritten_rows = []
        count = EpisodeCount()
        if cfg['model_path'] and os.path.exists(cfg['model_path']):
            count = self._resume(cfg['model_path'])
        if self.learner is None:
            if cfg['mode'] == 'evaluate':
                raise ValueError(f'parameter model_path: evaluate mode needs a saved model, '
                                 f'{cfg["model_path"]!r} does not exist')
            try:
                headings, shifts = nav_kernel_parts(cfg['action_kernel'], cfg['action_shift'])
            except ValueError as exc:
                raise ValueError(f'parameter action_kernel: {exc}') from exc
            kernel = StateActionKernel(GaussianKernel([cfg['state_variance']] * 2), headings,
                                       shifts)
            options = {k: cfg[k] for k in LEARNER_PARAMS + ('sigma',)}
            if cfg['explore_goal_known'] and cfg['explore_goal_bound']:
                options['explore_goal'] = (float(goal[0]), float(goal[1]), float(radius))
            try:
                self.learner = make_learner(cfg['method'], kernel,
                                            optimistic_value=NAV_OPTIMISTIC_VALUE, **options)
            except ValueError as exc:
                raise ValueError(f'learner parameters: {exc}') from exc
        eps0 = cfg['epsilon']
        if math.isnan(eps0):
            eps0 = default_epsilon(self.learner.method)
        self.schedule = EpsilonSchedule(eps0, cfg['epsilon_decay'])
        self.count = count
        shared = SharedLearner(self.learner)
        self.links = []
        for i, prefix in enumerate(prefixes):
            stepper = CompassStepper(self.task, action_mask=self.nav.action_mask,
                                     mask_sonar_window=self.nav.mask_sonar_window,
                                     mask_memory=self.nav.mask_memory)
            learner = self.learner if len(prefixes) == 1 else shared.view()
            agent = NavigationAgent(learner, stepper, self.schedule, self.rng,
                                    learn=cfg['mode'] == 'train', episode=count,
                                    robot=cfg['robot_offset'] + i,
                                    loop_cell=self.nav.loop_cell,
                                    train_loop_guard=self.nav.train_loop_guard)
            self.links.append(_Link(cfg['robot_offset'] + i, prefix, agent))
        self.finished = self.episode >= cfg['episodes']

        cmd_type = TwistStamped if cfg['use_stamped_cmd_vel'] else Twist
        # one command message refilled: publish serializes it before it returns
        self._cmd_msg = cmd_type()
        self.pub_stats = self.create_publisher(String, 'episode_stats',
                                               QoSProfile(depth=100))
        self.pub_markers = self.create_publisher(MarkerArray, 'learner_markers',
                                                 QoSProfile(depth=1))
        self.world_extent = occ.extent
        for link in self.links:
            p = link.prefix
            link.pub_cmd = self.create_publisher(cmd_type, p + 'cmd_vel', 10)
            sonar = ((PointCloud2, 'sonar_ring', self._on_sonar_ring)
                     if cfg['sonar_input'] == 'ring' else (Range, 'sonar', self._on_sonar))
            for msg_type, topic, handler in ((LaserScan, 'scan', self._on_scan), sonar,
                                             (Odometry, cfg['state_source'], self._on_pose)):
                self._subscribe_raw(link, msg_type, p + topic, handler)
            link.reset_client = (self.create_client(Trigger, p + cfg['reset_service'])
                                 if cfg['reset_service'] else None)
        self.create_timer(0.5, self._watch_sensors)
        # the learning an observation made due runs once the messages already in are
        # answered (a timer's event queues behind them): with several robots their commands
        # go out first, and the simulator steps the next period while the learner refits
        self._learn_timer = self.create_timer(1e-4, self._learn_due)
        self._learn_timer.cancel()
        robots = '' if len(self.links) == 1 else f', {len(self.links)} robots'
        mode = '' if cfg['mode'] == 'train' else (
            ', greedy' + (f' through a {self.nav.loop_cell:g} m loop guard'
                          if self.nav.loop_cell else ''))
        self.get_logger().info(
            f'{self.learner.method} on {cfg["world"]}, goal ({goal[0]:.2f}, {goal[1]:.2f}), '
            f'episode {self.episode + 1} of {cfg["episodes"]}{robots}{mode}; waiting for '
            f'scan and {cfg["state_source"]}')

    # the first robot's, as a single-robot node has them
    @property
    def agent(self):
        return self.links[0].agent

    @property
    def scan_check(self):
        return self.links[0].scan_check

    @property
    def scan_publishers(self):
        return self.links[0].scan_publishers

    # ------------------------------------------------------------------ persistence
    def _resume(self, path):
        try:
            learner, extra = load_model(path)
        except (ValueError, OSError) as exc:
            raise ValueError(f'parameter model_path: {exc}') from exc
        self.learner = learner
        episode = int(extra.get('episode', learner.episodes_))
        state = extra.get('rng')
        if state:
            self.rng.bit_generator.state = state
        per_robot = extra.get('robots') or {}
        self._trim_results(episode)
        mine = ''
        if per_robot:
            mine = ' (' + ', '.join(f'robot_{k}: {v}' for k, v in sorted(
                per_robot.items(), key=lambda kv: int(kv[0]))) + ')'
        self.get_logger().info(f'resumed {path}: {episode} episodes done, dictionary '
                               f'{learner.dictionary_size}{mine if len(per_robot) > 1 else ""}')
        return EpisodeCount(episode, per_robot)

    @property
    def episode(self):
        """Episodes done (over every robot), those of a resumed model included."""
        return self.count.done

    def _trim_results(self, episode):
        """Drop result rows of episodes the model does not hold (written just before a
        crash that came ahead of the checkpoint)."""
        path = self.cfg['results_path']
        if not path or not os.path.exists(path):
            return
        try:
            rows = read_results_strict(path)
        except ValueError as exc:
            raise ValueError(f'parameter results_path: {exc}') from exc
        keep = [r for r in rows if int(r['episode']) <= episode]
        if len(keep) != len(rows):
            write_results(path, keep)
            self.get_logger().info(f'{path}: dropped {len(rows) - len(keep)} row(s) past the '
                                   f'checkpoint')

    def _snapshot_now(self):
        """Copy the model as it is at an episode end: what a save writes, even if an episode
        is in progress (or was cut mid-update by Ctrl-C) when the save happens. With several
        robots, the others' episodes in progress are not in it (their dictionary entries
        are): a resume starts every robot on a new episode."""
        self._snapshot = model_snapshot(self.learner, extra={
            'episode': self.episode, 'rng': self.rng.bit_generator.state,
            'robots': self.count.state()['per_robot']})
        self._snapshot_saved = False

    def save(self):
        """Write the last episode-end snapshot, if it is not on disk yet."""
        path = self.cfg['model_path']
        if not path or self.cfg['mode'] == 'evaluate' or self._snapshot is None:
            return
        if not self._snapshot_saved:
            if self._unwritten_rows:
                # the model may not run ahead of the results: a resume drops the rows past
                # the model's episode count, so the two always agree
                self.get_logger().warning(f'model not saved to {path} while results rows '
                                          f'are waiting to be written',
                                          throttle_duration_sec=30.0)
                return
            try:
                save_snapshot(path, self._snapshot)
            except OSError as exc:  # a full disk, a folder gone: keep learning, try again
                self.get_logger().error(
                    f'could not save the model to {path} ({exc.strerror or exc}); the file '
                    f'keeps the last model saved, and the next episode end tries again')
                return
            self._snapshot_saved = True

    # ------------------------------------------------------------------ inputs
    def _subscribe_raw(self, link, msg_type, topic, handler):
        """Subscribe ``topic`` taking its messages serialized and decoding them with
        rosbags (``sim_bridge.messages.cdr_decoder``): each robot brings a scan, its pose and
        a few sonar readings every control period, and rclpy's own message building cost more
        than the learning. A message that does not decode is dropped with a warning."""
        decode = cdr_decoder(msg_type)

        def take(data):
            try:
                msg = decode(data)
            except ValueError as exc:
                self.get_logger().warning(f'{link.say}dropped a message on {topic}: {exc}',
                                          throttle_duration_sec=5.0)
                return
            handler(link, msg)

        self.create_subscription(msg_type, topic, take, qos_profile_sensor_data, raw=True)

    def _on_sonar(self, link, msg):
        try:
            i = int(msg.header.frame_id.rsplit('_', 1)[1])
        except (IndexError, ValueError):
            return
        link.agent.record_sonar(i, seconds(msg.header.stamp), msg.range)

    def _on_sonar_ring(self, link, msg):
        try:
            index, ranges = sonar_ring_readings(msg)
        except ValueError as exc:
            self.get_logger().warning(f'{link.say}dropped a sonar_ring message: {exc}',
                                      throttle_duration_sec=5.0)
            return
        t = seconds(msg.header.stamp)
        for i, r in zip(index.tolist(), ranges.tolist()):
            link.agent.record_sonar(i, t, r)

    def _on_pose(self, link, msg):
        self._reset_answered(link)
        p = msg.pose.pose
        pose = (p.position.x, p.position.y, quaternion_yaw(p.orientation))
        if all(math.isfinite(v) for v in pose):
            link.pose = pose
            link.pose_stamp = seconds(msg.header.stamp)
        else:
            self.get_logger().warning(f'{link.say}ignoring a non-finite pose {pose}',
                                      throttle_duration_sec=5.0)

    def _watch_sensors(self):
        now = time.monotonic()
        for link in self.links:
            self._watch(link, now)

    def _watch(self, link, now):
        n = self.count_publishers(link.prefix + 'scan')
        link.scan_publishers = n
        if n > 1:
            self.get_logger().warning(
                f'{n} publishers on {link.prefix}scan: scans that do not fit the stream are '
                f'dropped, but two sensors or simulators on one topic mix their readings',
                throttle_duration_sec=30.0)
        if link.waiting_reset:
            self._try_reset(link)
        if link.last_scan_wall is None:
            self.get_logger().info(f'{link.say}waiting for scan and pose ...',
                                   throttle_duration_sec=5.0)
            return
        if now - link.last_scan_wall > self.cfg['sensor_timeout'] and not self.finished:
            if not link.stalled:
                self._command(link, 0.0, 0.0)
                self.get_logger().warning(
                    f'{link.say}no scan for {now - link.last_scan_wall:.1f} s: robot stopped, '
                    f'waiting for scan and {self.cfg["state_source"]}')
            link.stalled = True

    def _on_scan(self, link, msg):
        self._reset_answered(link)
        self._learn(link)  # before its next observation, always
        t = seconds(msg.header.stamp)
        ranges, why = link.scan_check.check(msg.ranges, msg.angle_min, msg.angle_increment,
                                            msg.range_min, msg.range_max, t, link.pose_stamp)
        if ranges is None:
            self.get_logger().warning(f'{link.say}dropped a scan ({link.scan_check.dropped} so '
                                      f'far): {why}', throttle_duration_sec=5.0)
            return
        link.last_scan_wall = time.monotonic()
        if link.stalled:
            link.stalled = False
            self.get_logger().info(f'{link.say}sensors are back; carrying on')
        if self.finished or link.waiting_reset or link.pose is None:
            return
        if link.idle or (not link.agent.in_episode and not self._episode_left(link)):
            link.idle = True
            self._command(link, 0.0, 0.0)  # keeps a lockstep simulator's other robots going
            return
        angles = msg.angle_min + msg.angle_increment * np.arange(ranges.size)
        cmd = link.agent.observe(link.pose, t, ranges, angles)
        if cmd is not None:
            self._command(link, *cmd)  # one command per observation: lockstep steps on it
        if len(self.links) == 1:
            self._learn_now(link)  # after the command: the simulator steps meanwhile
        else:
            link.learn_due = True
            self._learn_timer.reset()

    def _learn_due(self):
        self._learn_timer.cancel()
        for link in self.links:
            self._learn(link)

    def _learn(self, link):
        if link.learn_due:
            link.learn_due = False
            self._learn_now(link)

    def _learn_now(self, link):
        if self.finished:
            return
        ended = link.agent.learn()
        if ended is not None:
            self._end_episode(link, ended)

    def _episode_left(self, link):
        """Whether an episode is left for ``link`` to start: those done and those the other
        robots run fall short of ``episodes``."""
        others = sum(k.busy for k in self.links if k is not link)
        return self.episode + others < self.cfg['episodes']

    def _end_episode(self, link, ended):
        stats = {
            'method': self.learner.method, 'env': f'nav-{self.cfg["world"]}',
            'seed': self.cfg['seed'], 'episode': ended.episode, 'steps': ended.steps,
            'return': ended.ret, 'outcome': ended.outcome,
            'dictionary_size': self.learner.dictionary_size,
            'relevance_vectors': self.learner.relevance_vectors,
            'wall_s': ended.wall_s, 'robot': ended.robot,
        }
        self.pub_stats.publish(String(data=json.dumps(stats)))
        # The row first, then the model: on resume, rows past the model's count are dropped,
        # so the results and the model always agree.
        self._append_result(stats)
        self._snapshot_now()
        if self.pub_markers.get_subscription_count():
            # drawn only when watched: the greedy values may need a solve (greedy_values)
            self.pub_markers.publish(self._markers())
        self.get_logger().info(f'{link.say}episode {ended.episode}: {ended.outcome} in '
                               f'{ended.steps} steps, return {ended.ret:.0f}, dictionary '
                               f'{stats["dictionary_size"]}')
        if self.episode % self.cfg['checkpoint_every'] == 0:
            self.save()
        self._command(link, 0.0, 0.0)
        if self.episode >= self.cfg['episodes']:
            self.finished = True
            for k in self.links if len(self.links) > 1 else ():
                k.agent.abort()  # the others' episodes in progress are not needed
                self._command(k, 0.0, 0.0)
            self.save()
            self.get_logger().info(f'all {self.episode} episodes done')
            return
        if not self._episode_left(link):
            link.idle = True
            return
        self._request_reset(link)

    def _markers(self, spacing=1.0):
        """RViz markers: the dictionary's states (points) and the greedy action on a grid
        over the map (arrows of 0.4 m along the chosen heading)."""
        stamp = self.get_clock().now().to_msg()
        dic = Marker(type=Marker.POINTS, action=Marker.ADD, ns='dictionary', id=0)
        dic.header.frame_id, dic.header.stamp = 'map', stamp
        dic.scale.x = dic.scale.y = 0.08
        dic.color.r, dic.color.b, dic.color.a = 0.2, 1.0, 1.0
        for x, y in self.learner.dictionary.states_:
            dic.points.append(Point(x=float(x), y=float(y), z=0.05))
        pol = Marker(type=Marker.LINE_LIST, action=Marker.ADD, ns='greedy_policy', id=1)
        pol.header.frame_id, pol.header.stamp = 'map', stamp
        pol.scale.x = 0.03
        pol.color.g, pol.color.a = 0.8, 1.0
        x0, y0, x1, y1 = self.world_extent
        grid = np.array([(x, y) for x in np.arange(x0 + spacing / 2, x1, spacing)
                         for y in np.arange(y0 + spacing / 2, y1, spacing)])
        if grid.size:
            best = self.learner.q_values_batch(grid, explore=False).argmax(axis=1)
            for (x, y), a in zip(grid, best):
                th = heading_angle(int(a))
                pol.points.append(Point(x=float(x), y=float(y), z=0.05))
                pol.points.append(Point(x=float(x + 0.4 * math.cos(th)),
                                        y=float(y + 0.4 * math.sin(th)), z=0.05))
        return MarkerArray(markers=[dic, pol])

    def _append_result(self, stats):
        path = self.cfg['results_path']
        if not path:
            return
        self._unwritten_rows.append(stats)
        try:
            while self._unwritten_rows:
                append_result(path, self._unwritten_rows[0])
                self._unwritten_rows.pop(0)
        except OSError as exc:
            self.get_logger().error(
                f'could not write to {path} ({exc.strerror or exc}); {len(self._unwritten_rows)} '
                f'row(s) kept to write at the next episode end')

    def _request_reset(self, link):
        if link.reset_client is None:
            return
        link.waiting_reset = True
        link.reset_sent_at = None
        self._try_reset(link)

    def _try_reset(self, link):
        """Call the reset service once it is there; call again if an answer never comes
        (the simulator was restarted mid-call)."""
        now = time.monotonic()
        if link.reset_sent_at is not None and now - link.reset_sent_at < 10.0:
            return
        if not link.reset_client.service_is_ready():
            self.get_logger().info(f'waiting for the reset service '
                                   f'{link.prefix}{self.cfg["reset_service"]}',
                                   throttle_duration_sec=5.0)
            return
        link.reset_sent_at = now
        link.reset_future = fut = link.reset_client.call_async(Trigger.Request())
        fut.add_done_callback(lambda f, k=link: self._on_reset_done(k, f))

    def _reset_answered(self, link):
        """Take the reset's answer before a message that came after it: rclpy runs a
        future's callbacks as a task of their own, which can come after the simulator's
        first observation from the new pose (published after its answer)."""
        fut = link.reset_future
        if link.waiting_reset and fut is not None and fut.done():
            self._on_reset_done(link, fut)

    def _on_reset_done(self, link, fut):
        if not link.waiting_reset or fut is not link.reset_future:
            return
        link.waiting_reset = False
        link.reset_future = None
        link.pose = None  # take the pose published after the reset
        res = fut.result()
        if res is None or not res.success:
            self.get_logger().warning(f'{link.say}reset failed: '
                                      f'{getattr(res, "message", "no answer")}')

    def _command(self, link, v, w):
        msg = twist = self._cmd_msg
        if isinstance(msg, TwistStamped):
            msg.header.stamp = self.get_clock().now().to_msg()
            twist = msg.twist
        twist.linear.x, twist.angular.z = float(v), float(w)
        link.pub_cmd.publish(msg)


def main(args=None):
    return run_node('learner', LearnerNode, args, until=lambda node: node.finished,
                    on_exit=LearnerNode.save)


if __name__ == '__main__':
    sys.exit(main())
