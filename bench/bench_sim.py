"""Simulator speed: headless steps per second, and lockstep round trips over ROS.

Headless (one process, world S1, 100 Hz physics): physics alone (the baseline), physics
plus laser and sonar every step, and sensors at 10 Hz. The core against its previous
implementation (``bench/sim_baseline.py``), alternated in the same run: microseconds per
control period of physics, a laser scan and four sonar transducers. With
``--baseline-commit`` (default: the commit before the speed-up), headless compass steps per
second of the navigation environment under random actions (the simulator's share of a
learning step) and, with ``--train-episodes N``, of ``rvmtd-experiment --env nav-s1`` for
GPTD and RVMTD, this tree against that commit's, run alternately in subprocesses. The
messages of one lockstep observation (scan, four sonar ranges, two odometries), built fresh
against refilled as the simulator node does, and what each costs to fill and to publish.
Over ROS: command -> observation round trips per second against a lockstep simulator
process, beside a bare DDS ping-pong between two processes measured in the same run (the
floor). Run from the repo root:

    .venv/bin/python bench/bench_sim.py [--train-episodes 10]
"""

from __future__ import annotations

import argparse
import csv
import os
import signal
import subprocess
import sys
import tempfile
import time

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
os.environ.setdefault('ROS_DOMAIN_ID', str(100 + os.getpid() % 100))

import numpy as np  # noqa: E402
from rvmtd_core.threads import limit_blas_threads  # noqa: E402
from sim_bridge.maps import load_map_yaml  # noqa: E402
from sim_bridge.sensors import LaserSpec  # noqa: E402
from sim_bridge.world import World  # noqa: E402
from sim_bridge.worlds import maps_dir  # noqa: E402


def headless(steps, laser_range):
    occ = load_map_yaml(os.path.join(maps_dir(), 's1.yaml'))
    w = World(occ, seed=0, laser=LaserSpec(range_max=laser_range))
    w.command(0.5, 0.4)
    out = {}
    for name, every in (('physics only', 0), ('sensors every step', 1),
                        ('sensors at 10 Hz', 10)):
        w.reset()
        w.command(0.5, 0.4)
        t0 = time.perf_counter()
        for i in range(steps):
            w.step()
            if every and i % every == 0:
                w.laser()
                w.sonar()
        out[name] = steps / (time.perf_counter() - t0)
    return out


HERE = os.path.dirname(os.path.abspath(__file__))
#: The commit before the simulator's speed-up: the baseline of the before/after figures.
BASELINE_COMMIT = '726dccc'


def core_vs_baseline(periods, laser_range, rounds=7):
    """Microseconds per control period, baseline core against the current, alternated;
    the median over ``rounds``."""
    sys.path.insert(0, HERE)
    import sim_baseline

    occ = load_map_yaml(os.path.join(maps_dir(), 's1.yaml'))
    cmds = np.random.default_rng(0).uniform([-0.2, -1.7], [0.75, 1.7], (periods, 2))
    worlds = {name: cls(occ, seed=0, laser=LaserSpec(range_max=laser_range))
              for name, cls in (('baseline', sim_baseline.World), ('current', World))}
    start = worlds['current'].random_free_pose(rng=np.random.default_rng(1))
    poses = []  # sensing along the trajectory the physics drives
    w = worlds['current']
    w.reset(pose=start)
    for v, om in cmds:
        w.command(v, om)
        w.step(0.1)
        poses.append(w.pose)

    def physics(w):
        w.reset(pose=start)
        for v, om in cmds:
            w.command(v, om)
            w.step(0.1)

    def laser(w):
        for pose in poses:
            w.caster.laser(pose, w.laser_spec)

    def sonar(w):
        for i, pose in enumerate(poses):
            w.caster.sonar(pose, w.sonar_spec, only=[(4 * i + j) % 16 for j in range(4)])

    out = {}
    for job, fn in (('physics, 0.1 s', physics), (f'laser scan, {laser_range:g} m', laser),
                    ('sonar, 4 transducers', sonar)):
        times = {'baseline': [], 'current': []}
        for _ in range(rounds):
            for name, w in worlds.items():
                t0 = time.perf_counter()
                fn(w)
                times[name].append((time.perf_counter() - t0) / periods * 1e6)
        out[job] = (float(np.median(times['baseline'])), float(np.median(times['current'])))
    return out


def _env_rate(steps):
    """Compass steps per second of the headless navigation environment, random actions."""
    from rvmtd_ros.nav_env import NavigationEnv

    env = NavigationEnv('s1', seed=0)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(int(rng.integers(8)))
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def _baseline_tree(commit, into):
    root = os.path.dirname(HERE)
    os.makedirs(into, exist_ok=True)
    try:
        archive = subprocess.run(['git', '-C', root, 'archive', commit], check=True,
                                 capture_output=True).stdout
        subprocess.run(['tar', '-x', '-C', into], input=archive, check=True)
    except (OSError, subprocess.CalledProcessError) as exc:
        print(f'  baseline commit {commit} not available: {exc}')
        return None
    return into


def _in_tree(tree, args):
    env = {**os.environ, 'PYTHONPATH': tree}
    return subprocess.run([sys.executable, *args], env=env, check=True, capture_output=True,
                          text=True, cwd=tree).stdout


def _train_rate(tree, method, episodes, out):
    _in_tree(tree, ['-m', 'rvmtd_ros.experiment', '--env', 'nav-s1', '--method', method,
                    '--episodes', str(episodes), '--seeds', '1', '--eval-every', '0',
                    '--no-plots', '--no-progress', '--out', out])
    with open(os.path.join(out, 'results.csv')) as f:
        rows = list(csv.DictReader(f))
    steps = sum(int(r['steps']) for r in rows)
    return steps / sum(float(r['wall_s']) for r in rows), steps


def before_after(commit, env_steps, train_episodes, rounds):
    """This tree's headless speed against ``commit``'s, alternated in subprocesses."""
    current = os.path.dirname(HERE)
    with tempfile.TemporaryDirectory() as tmp:
        base = _baseline_tree(commit, os.path.join(tmp, 'baseline'))
        if base is None:
            return
        trees = (('baseline', base), ('current', current))
        rates = {name: [] for name, _ in trees}
        for _ in range(rounds):
            for name, tree in trees:
                # this script, importing the tree's code
                rate, where = _in_tree(tree, [os.path.abspath(__file__), '--env-rate',
                                              str(env_steps)]).split()
                if not os.path.abspath(where).startswith(os.path.abspath(tree) + os.sep):
                    raise RuntimeError(f'{name} run imported {where}, not from {tree}')
                rates[name].append(float(rate))
        b, c = (float(np.median(rates[n])) for n, _ in trees)
        print(f'  {"env, random actions":22s} {b:8.1f} -> {c:8.1f} compass steps/s  '
              f'({c / b:.2f}x; median of {rounds}, alternated)')
        for method in ('gptd', 'rvmtd') if train_episodes else ():
            rates = {name: [] for name, _ in trees}
            steps = {}
            for r in range(rounds if train_episodes <= 3 else 2):
                for name, tree in trees:
                    rate, steps[name] = _train_rate(tree, method, train_episodes,
                                                    os.path.join(tmp, f'{name}-{method}-{r}'))
                    rates[name].append(rate)
            b, c = (float(np.median(rates[n])) for n, _ in trees)
            same = 'same steps' if steps['baseline'] == steps['current'] else 'OTHER STEPS'
            print(f'  {method + f", {train_episodes} episodes":22s} {b:8.1f} -> {c:8.1f} '
                  f'compass steps/s  ({c / b:.2f}x; {same}: {steps["current"]})')


def message_building(n, laser_range):
    """Microseconds to build one period's observation messages: fresh, and refilled."""
    from sim_bridge import messages as conv
    from sim_bridge.sensors import SonarSpec

    laser, sonar = LaserSpec(range_max=laser_range), SonarSpec()
    ranges = np.random.default_rng(0).uniform(0.1, laser_range, laser.beams)
    reuse = conv.ObservationMessages(laser, sonar)

    def fresh(t, only):
        conv.laser_scan(ranges, laser, t)
        conv.sonar_ranges(ranges[:4], sonar, t, only=only)
        conv.odometry((1.0, 2.0, 0.3), (0.5, 0.1), t, 'map')
        conv.odometry((1.0, 2.0, 0.3), (0.5, 0.1), t, 'odom')

    def refill(t, only):
        reuse.laser_scan(ranges, t)
        reuse.sonar_ranges(ranges[:4], t, only=only)
        reuse.odometry((1.0, 2.0, 0.3), (0.5, 0.1), t, 'map')
        reuse.odometry((1.0, 2.0, 0.3), (0.5, 0.1), t, 'odom')

    out = {}
    for name, build in (('built fresh', fresh), ('refilled', refill)):
        t0 = time.perf_counter()
        for i in range(n):
            build(0.1 * i, [(4 * i + j) % 16 for j in range(4)])
        out[name] = (time.perf_counter() - t0) / n * 1e6
    return out


def publish_costs(node, n, laser_range):
    """Microseconds to fill and to publish each message of one observation, as the
    simulator node does, each topic with a subscriber in this process."""
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import LaserScan, Range
    from sim_bridge import messages as conv
    from sim_bridge.sensors import SonarSpec
    from std_msgs.msg import Bool

    laser, sonar = LaserSpec(range_max=laser_range), SonarSpec()
    ranges = np.random.default_rng(0).uniform(0.1, laser_range, laser.beams)
    reuse = conv.ObservationMessages(laser, sonar)
    pose, vel = np.array([1.0, 2.0, 0.3]), (0.5, 0.1)
    fills = (
        ('clock', Clock, lambda t: reuse.clock(t)),
        ('collision', Bool, lambda t: reuse.collision(False)),
        ('sonar (one of 4)', Range, lambda t: reuse.sonar_ranges(ranges[:1], t, only=[3])[0]),
        ('odometry (one of 2)', Odometry, lambda t: reuse.odometry(pose, vel, t, 'odom')),
        ('scan', LaserScan, lambda t: reuse.laser_scan(ranges, t)),
    )
    out = {}
    for name, msg_type, fill in fills:
        topic = 'bench_' + ''.join(c for c in name.split()[0] if c.isalnum())
        pub = node.create_publisher(msg_type, topic, 50)
        sub = node.create_subscription(msg_type, topic, lambda m: None, 50)
        t0 = time.perf_counter()
        for i in range(n):
            msg = fill(0.1 * i)
        t_fill = (time.perf_counter() - t0) / n * 1e6
        t0 = time.perf_counter()
        for _ in range(n):
            pub.publish(msg)
        out[name] = (t_fill, (time.perf_counter() - t0) / n * 1e6)
        node.destroy_subscription(sub)
        node.destroy_publisher(pub)
    return out


def _wait(cond, timeout, executor):
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.01)
    return cond()


def over_ros(n, laser_range=8.0, publish_n=2000):
    import rclpy
    from geometry_msgs.msg import Twist
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import LaserScan
    from std_msgs.msg import Header

    here = os.path.dirname(os.path.abspath(__file__))
    procs = [
        subprocess.Popen([sys.executable, os.path.join(here, 'echo_node.py')]),
        subprocess.Popen([sys.executable, '-m', 'sim_bridge.simulator_node', '--ros-args',
                          '-p', 'lockstep:=true', '-p', 'idle_republish:=0.5']),
    ]
    rclpy.init()
    node = rclpy.create_node('bench_probe')
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    got = {'pong': 0, 'scan': 0}
    node.create_subscription(Header, 'pong', lambda m: got.__setitem__('pong', got['pong'] + 1),
                             10)
    node.create_subscription(LaserScan, 'scan',
                             lambda m: got.__setitem__('scan', got['scan'] + 1), 10)
    ping = node.create_publisher(Header, 'ping', 10)
    cmd = node.create_publisher(Twist, 'cmd_vel', 10)
    results = {}
    try:
        results['publish'] = publish_costs(node, publish_n, laser_range)
        for name, pub, key, msg in (('DDS ping-pong (floor)', ping, 'pong', Header()),
                                    ('lockstep cmd_vel -> scan', cmd, 'scan', Twist())):
            ok = _wait(lambda pub=pub, key=key: pub.get_subscription_count() > 0
                       and (key != 'scan' or got['scan'] > 0), 30, ex)
            if not ok:
                results[name] = float('nan')
                continue
            for _ in range(20):  # warm up
                k = got[key]
                pub.publish(msg)
                _wait(lambda k=k, key=key: got[key] > k, 5, ex)
            rtts = []
            for _ in range(n):
                k = got[key]
                t0 = time.perf_counter()
                pub.publish(msg)
                _wait(lambda k=k, key=key: got[key] > k, 5, ex)
                rtts.append(time.perf_counter() - t0)
            results[name] = (1.0 / np.mean(rtts), np.median(rtts) * 1e3,
                             np.percentile(rtts, 99) * 1e3)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        for p in procs:
            p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
    return results


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--steps', type=int, default=5000)
    ap.add_argument('--round-trips', type=int, default=500)
    ap.add_argument('--laser-range', type=float, default=8.0)
    ap.add_argument('--periods', type=int, default=200,
                    help='control periods per round of the core against its baseline')
    ap.add_argument('--baseline-commit', default=BASELINE_COMMIT,
                    help='the commit whose tree the headless before/after runs against '
                    '("" to skip)')
    ap.add_argument('--env-steps', type=int, default=300,
                    help='compass steps per run of the environment before/after')
    ap.add_argument('--train-episodes', type=int, default=0,
                    help='episodes of rvmtd-experiment per method before/after (0: skip)')
    ap.add_argument('--rounds', type=int, default=3, help='alternated runs per tree')
    ap.add_argument('--no-ros', action='store_true', help='headless figures only')
    ap.add_argument('--env-rate', type=int, default=0, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.env_rate:  # a subprocess of before_after, maybe in the baseline's tree
        import rvmtd_ros.nav_env

        print(f'{_env_rate(a.env_rate):.3f} {rvmtd_ros.nav_env.__file__}')
        return
    print(f'headless, world s1, laser range {a.laser_range} m, one core:')
    res = headless(a.steps, a.laser_range)
    base = res['physics only']
    for name, v in res.items():
        print(f'  {name:22s} {v:10.0f} steps/s  ({v / base:.3f} of physics alone; '
              f'{v * 0.05:.0f}x real time at 20 Hz)')
    print('the core against its previous implementation (bench/sim_baseline.py), per control '
          'period:')
    for name, (b, c) in core_vs_baseline(a.periods, a.laser_range).items():
        print(f'  {name:22s} {b:8.1f} -> {c:8.1f} us  ({b / c:.2f}x faster)')
    if a.baseline_commit:
        print(f'headless navigation, this tree against {a.baseline_commit}:')
        before_after(a.baseline_commit, a.env_steps, a.train_episodes, a.rounds)
    msgs = message_building(a.steps, a.laser_range)
    print('the messages of one observation (scan, 4 sonar, 2 odometry):')
    for name, us in msgs.items():
        print(f'  {name:22s} {us:10.1f} us  ({us / msgs["built fresh"]:.2f} of built fresh)')
    if a.no_ros:
        return
    ros = over_ros(a.round_trips, a.laser_range)
    print('each message of an observation, refilled, then published (one subscriber):')
    for name, (fill, pub) in ros.pop('publish', {}).items():
        print(f'  {name:22s} fill {fill:7.1f} us  publish {pub:7.1f} us')
    print('over ROS, two processes:')
    for name, v in ros.items():
        if isinstance(v, float):
            print(f'  {name:26s} did not connect')
        else:
            print(f'  {name:26s} {v[0]:8.0f} round trips/s, median {v[1]:.3f} ms, '
                  f'p99 {v[2]:.3f} ms')


if __name__ == '__main__':
    limit_blas_threads()
    main()
