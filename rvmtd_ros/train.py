"""``rvmtd-train``: one command that trains over ROS 2 and leaves everything in one folder.

    rvmtd-train --world s1 --method rvmtd --episodes 100 --seed 0 --out runs/s1

Starts the simulator (lockstep), the learner and the recorder as separate processes in a
ROS domain of their own (localhost only), forwards Ctrl-C to them and ends every one. In
``--out`` it leaves ``results.csv``, ``summary.json``, ``fig4.png`` (mean return over the
last 100 episodes), ``fig5.png`` (greedy trajectories of the learned model), the bag
(``bag/``), the model (``model.npz``) and the nodes' logs (``logs/``). Rerunning into the
same folder resumes from its model.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import time

from rvmtd_core.persistence import atomic_write_bytes
from rvmtd_core.presets import METHODS
from rvmtd_core.results import read_results, summarise
from rvmtd_core.threads import limit_blas_threads
from sim_bridge.maps import MapError
from sim_bridge.worlds import load_world


def _node(module, params, log_path, env):
    cmd = [sys.executable, '-m', module, '--ros-args']
    for k, v in params.items():
        cmd += ['-p', f'{k}:={v}']
    log = open(log_path, 'a')
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                            start_new_session=True), log


def _stop(procs, timeout=10.0):
    for p, _ in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout
    for p, log in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
        log.close()


def build_parser():
    p = argparse.ArgumentParser(prog='rvmtd-train', description=__doc__.split('\n')[0])
    p.add_argument('--world', default='s1', help='s1, s2 or a task YAML')
    p.add_argument('--method', default='rvmtd', choices=METHODS)
    p.add_argument('--episodes', type=int, default=100)
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--max-steps', type=int, default=100)
    p.add_argument('--out', default='runs/train')
    p.add_argument('--domain-id', type=int, default=None,
                   help='ROS_DOMAIN_ID for the run (default: a random one)')
    p.add_argument('--no-bag', action='store_true', help='do not record a bag')
    p.add_argument('--time-limit', type=float, default=None,
                   help='stop after this many seconds (the episode in progress is dropped, '
                        'every finished one is kept), then summarise')
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    if args.episodes < 1:
        print('rvmtd-train: error: --episodes must be >= 1', file=sys.stderr)
        return 2
    try:  # a world it cannot train on is refused before any node starts
        load_world(args.world, need_task=True)
    except MapError as exc:
        print(f'rvmtd-train: error: --world: {exc}', file=sys.stderr)
        return 2
    limit_blas_threads()
    out = os.path.abspath(args.out)
    os.makedirs(os.path.join(out, 'logs'), exist_ok=True)
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['ROS_DOMAIN_ID'] = str(args.domain_id if args.domain_id is not None
                               else random.randint(1, 100))
    env.setdefault('ROS_LOG_DIR', os.path.join(out, 'logs', 'ros'))
    results = os.path.join(out, 'results.csv')
    model = os.path.join(out, 'model.npz')
    bag = os.path.join(out, 'bag')
    if os.path.exists(bag):
        bag = os.path.join(out, f'bag_{time.strftime("%Y%m%d-%H%M%S")}')
    done_before = len(read_results(results)) if os.path.exists(results) else 0
    procs = []
    interrupted = False
    t0 = time.monotonic()
    try:
        if not args.no_bag:
            procs.append(_node('rvmtd_ros.recorder_node', {'bag_path': bag},
                               os.path.join(out, 'logs', 'recorder.log'), env))
        procs.append(_node('sim_bridge.simulator_node',
                           {'world': args.world, 'lockstep': 'true', 'seed': args.seed},
                           os.path.join(out, 'logs', 'simulator.log'), env))
        learner, llog = _node('rvmtd_ros.learner_node', {
            'world': args.world, 'method': args.method, 'episodes': args.episodes,
            'max_steps': args.max_steps, 'seed': args.seed, 'model_path': model,
            'results_path': results}, os.path.join(out, 'logs', 'learner.log'), env)
        procs.append((learner, llog))
        print(f'training {args.method} on {args.world} for {args.episodes} episodes '
              f'(ROS_DOMAIN_ID={env["ROS_DOMAIN_ID"]}); logs in {out}/logs', flush=True)
        last = -1
        while learner.poll() is None:
            time.sleep(1.0)
            if args.time_limit and time.monotonic() - t0 > args.time_limit:
                print(f'time limit of {args.time_limit:.0f} s reached: stopping', flush=True)
                break
            n = len(read_results(results)) - done_before if os.path.exists(results) else 0
            if n != last and n > 0:
                rows = read_results(results)[-min(n, 10):]
                mean = sum(float(r['return']) for r in rows) / len(rows)
                print(f'  episode {n + done_before}/{args.episodes}: mean return of the last '
                      f'{len(rows)} {mean:.1f}  ({time.monotonic() - t0:.0f} s)', flush=True)
                last = n
            for p, _ in procs[:-1]:
                if p.poll() is not None:
                    raise RuntimeError(f'a node exited early (code {p.returncode}); see '
                                       f'{out}/logs')
        if learner.poll() is not None and learner.returncode != 0:
            raise RuntimeError(f'the learner exited with code {learner.returncode}; see '
                               f'{out}/logs/learner.log')
    except KeyboardInterrupt:
        interrupted = True
        print('\ninterrupted: stopping the nodes (the model keeps every finished episode)',
              file=sys.stderr)
    except RuntimeError as exc:
        print(f'rvmtd-train: error: {exc}', file=sys.stderr)
        _stop(procs)
        return 1
    finally:
        _stop(procs)
    return _finish(out, results, model, bag, args, interrupted)


def _finish(out, results, model, bag, args, interrupted):
    from rvmtd_ros.plot import fig4, fig5

    if not os.path.exists(results):
        print('no episode finished; nothing to summarise', file=sys.stderr)
        return 130 if interrupted else 1
    rows = read_results(results)
    summary = summarise(rows)
    atomic_write_bytes(os.path.join(out, 'summary.json'),
                       lambda f: f.write(json.dumps(summary, indent=2).encode()))
    paths = [fig4([results], os.path.join(out, 'fig4.png'))]
    if os.path.exists(model):
        try:
            paths.append(fig5(args.world, os.path.join(out, 'fig5.png'), model=model))
        except (ValueError, OSError) as exc:
            print(f'rvmtd-train: no fig5: {exc}', file=sys.stderr)
    print(f'results: {results}\nsummary: {os.path.join(out, "summary.json")}')
    for p in paths:
        print(f'plot:    {p}')
    print(f'model:   {model}')
    if os.path.exists(bag):
        print(f'bag:     {bag}')
    return 130 if interrupted else 0


if __name__ == '__main__':
    sys.exit(main())
