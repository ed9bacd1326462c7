"""Navigation training speed and learning, headless against over ROS in lockstep, or over
ROS with several robots against one.

Without ``--robots`` it runs the same task (world, method, seeds, episodes) headless
(``rvmtd-experiment --env nav-<world>``) and over ROS (``rvmtd-train``: simulator, learner
and recorder processes), in this one command, and prints compass steps per second of each,
their ratio, and the mean return of the last episodes. Run from the repo root:

    .venv/bin/python bench/bench_train.py --world s1 --episodes 10 --seeds 1

With ``--robots 1 2 4 8`` it trains over ROS with each robot count in turn (``rvmtd-train
--robots N --simulators K``, the same total episodes, no bag), and prints per count:
compass steps per wall second while every robot has an episode to run
(``bench/robot_rates.py``), its ratio to the first count's in this same command, the CPU
use of each process over that time (fraction of one core, from ``/proc``; in brackets the
time its threads waited for a core, as a fraction of the window; and how much of the
machine's cores stood idle meanwhile, to tell a run bound by its round trips from one
bound by the CPU the machine had left), and the learning
figures at equal total episodes (mean return of the last 100, or of the last half if
fewer, and the greedy policy's reach from summary.json):

    .venv/bin/python bench/bench_train.py --robots 1 2 4 8 --episodes 40
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile

import numpy as np
from rvmtd_core.results import read_results

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import robot_rates  # noqa: E402


def _rate(rows):
    steps = sum(int(r['steps']) for r in rows)
    wall = sum(float(r['wall_s']) for r in rows)
    return steps / wall if wall else float('nan'), steps


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--world', default='s1')
    ap.add_argument('--method', default='rvmtd')
    ap.add_argument('--episodes', type=int, default=10)
    ap.add_argument('--seeds', type=int, default=1)
    ap.add_argument('--out', default=None)
    ap.add_argument('--robots', type=int, nargs='+', default=None,
                    help='robot counts to compare over ROS (e.g. 1 2 4 8)')
    ap.add_argument('--simulators', type=int, default=1,
                    help='with --robots: simulator processes (at most the robot count)')
    ap.add_argument('--max-steps', type=int, default=None)
    ap.add_argument('--seed-offset', type=int, default=0)
    a = ap.parse_args()
    out = a.out or tempfile.mkdtemp(prefix='bench_train_')
    if a.robots:
        return robots_main(a, out)
    bindir = os.path.dirname(sys.executable)
    head = os.path.join(out, 'headless')
    subprocess.run([os.path.join(bindir, 'rvmtd-experiment'), '--env', f'nav-{a.world}',
                    '--method', a.method, '--episodes', str(a.episodes), '--seeds',
                    str(a.seeds), '--out', head, '--eval-every', '0', '--no-plots',
                    '--no-progress'], check=True, stdout=subprocess.DEVNULL)
    ros_rows = []
    for seed in range(a.seeds):
        d = os.path.join(out, f'ros_seed{seed}')
        subprocess.run([os.path.join(bindir, 'rvmtd-train'), '--world', a.world, '--method',
                        a.method, '--episodes', str(a.episodes), '--seed', str(seed),
                        '--out', d], check=True, stdout=subprocess.DEVNULL)
        ros_rows += read_results(os.path.join(d, 'results.csv'))
    head_rows = read_results(os.path.join(head, 'results.csv'))
    h_rate, h_steps = _rate(head_rows)
    r_rate, r_steps = _rate(ros_rows)
    last = max(1, a.episodes // 3)
    for name, rows, rate, steps in (('headless', head_rows, h_rate, h_steps),
                                    ('ROS lockstep', ros_rows, r_rate, r_steps)):
        by_seed = {}
        for r in rows:
            by_seed.setdefault(r['seed'], []).append(float(r['return']))
        tail = np.mean([np.mean(v[-last:]) for v in by_seed.values()])
        print(f'{name:13s} {rate:7.1f} compass steps/s over {steps} steps; mean return of '
              f'the last {last} episodes {tail:.0f}')
    print(f'ROS / headless speed ratio: {r_rate / h_rate:.2f}   (files in {out})')


def _sample_run(proc, out, samples, period=0.5):
    """Sample the CPU seconds of every process of the run into ``out`` (marked by
    ``RVMTD_TRAIN_OUT``) until ``proc`` ends."""
    import time

    names = {}
    while proc.poll() is None:
        for d in os.listdir('/proc'):
            if not d.isdigit():
                continue
            pid = int(d)
            if pid not in names:
                try:
                    with open(f'/proc/{pid}/environ', 'rb') as f:
                        mine = f'RVMTD_TRAIN_OUT={out}'.encode() in f.read().split(b'\0')
                    with open(f'/proc/{pid}/cmdline', 'rb') as f:
                        cmd = f.read().split(b'\0')
                except OSError:
                    continue
                names[pid] = _proc_name(cmd) if mine else None
        now = {'machine idle': robot_rates.machine_idle_seconds()}
        for pid, name in names.items():
            if name is not None:
                cpu = robot_rates.proc_cpu_seconds(pid)
                if cpu is not None:
                    now[name] = cpu
                wait = robot_rates.proc_runqueue_seconds(pid)
                if wait is not None:
                    now[name + ' runq'] = wait
        samples.append((time.time(), now))
        time.sleep(period)


def _proc_name(cmd):
    text = b' '.join(cmd).decode(errors='replace')
    for module, name in (('simulator_node', 'simulator'), ('learner_node', 'learner'),
                         ('recorder_node', 'recorder')):
        if module in text:
            m = [c for c in cmd if c.startswith(b'__node:=')]
            return m[0].decode().split('=', 1)[1] if m else name
    return 'rvmtd-train' if 'rvmtd_ros.train' in text else None


def robots_main(a, out):
    import json
    import threading

    bindir = os.path.dirname(sys.executable)
    table = []
    for n in a.robots:
        for seed in range(a.seed_offset, a.seed_offset + a.seeds):
            d = os.path.join(out, f'robots{n}_seed{seed}')
            cmd = [os.path.join(bindir, 'rvmtd-train'), '--world', a.world, '--method',
                   a.method, '--episodes', str(a.episodes), '--seed', str(seed), '--out', d,
                   '--robots', str(n), '--simulators', str(min(a.simulators, n)), '--no-bag']
            if a.max_steps:
                cmd += ['--max-steps', str(a.max_steps)]
            samples = []
            proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
            sampler = threading.Thread(target=_sample_run, args=(proc, d, samples))
            sampler.start()
            proc.wait()
            sampler.join()
            if proc.returncode:
                raise SystemExit(f'rvmtd-train exited with {proc.returncode}; see {d}/logs')
            rows = read_results(os.path.join(d, 'results.csv'))
            with open(os.path.join(d, 'logs', 'learner.log'), errors='replace') as f:
                spans = robot_rates.episode_spans(f.read(), rows)
            rate, t0, t1 = robot_rates.steady_rate(spans, n)
            cpu = robot_rates.cpu_shares(samples, t0, t1)
            with open(os.path.join(d, 'summary.json')) as f:
                summary = next(iter(json.load(f).values()))
            returns = [float(r['return']) for r in rows]
            last = min(100, max(1, len(returns) // 2))
            table.append({'robots': n, 'seed': seed, 'rate': rate, 'window_s': t1 - t0,
                          'cpu': cpu, 'last_mean': float(np.mean(returns[-last:])),
                          'last': last, 'reach': summary.get('greedy_reach'),
                          'dictionary': summary.get('dictionary_size')})
    base = np.mean([t['rate'] for t in table if t['robots'] == a.robots[0]])
    print(f'{a.method} on {a.world}, {a.episodes} episodes per run, over ROS in lockstep '
          f'({a.simulators} simulator process(es) at most); files in {out}')
    print('robots seed  steps/s  ratio  window  CPU (fraction of one core; waiting for a '
          'core)         last-mean  reach  dict')
    for t in table:
        shares = t['cpu']
        cpu = '  '.join(f'{k} {v:.2f} ({shares.get(k + " runq", float("nan")):.2f})'
                        for k, v in sorted(shares.items())
                        if k not in ('rvmtd-train', 'machine idle') and not k.endswith(' runq'))
        cpu += f'  (machine idle {shares.get("machine idle", float("nan")):.2f})'
        reach = '-' if t['reach'] is None else f'{t["reach"]:.2f}'
        print(f'{t["robots"]:6d} {t["seed"]:4d} {t["rate"]:8.1f} {t["rate"] / base:6.2f} '
              f'{t["window_s"]:6.0f}s  {cpu:62s} {t["last_mean"]:8.1f}({t["last"]}) '
              f'{reach:>5s} {t["dictionary"]:5.0f}')


if __name__ == '__main__':
    main()
