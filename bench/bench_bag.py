"""Bag bytes per control period: uncompressed, zstd (the default) and the light profile.

    python bench/bench_bag.py [--episodes 4] [--max-steps 20]

One lockstep run (simulator and learner processes, as ``rvmtd-train`` starts them) is
recorded by three recorders at once, so all three see the same messages: ``compression:=
none`` (the bags before compression), the default (zstd MCAP chunks) and ``profile:=light``.
Prints each bag's bytes, bytes per scan the simulator published, and the ratio to the
uncompressed bag; each bag is read back with ``rosbags``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rvmtd_ros.train import pick_domain

PROFILES = (('uncompressed', {'compression': 'none'}), ('zstd (default)', {}),
            ('light', {'profile': 'light'}))


def _start(module, params, name=None, env=None, log=None):
    cmd = [sys.executable, '-m', module, '--ros-args']
    for k, v in params.items():
        cmd += ['-p', f'{k}:={v}']
    if name:
        cmd += ['-r', f'__node:={name}']
    return subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT)


def _messages(bag):
    from rosbags.highlevel import AnyReader

    with AnyReader([bag]) as reader:
        return {c.topic: c.msgcount for c in reader.connections}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--episodes', type=int, default=4)
    p.add_argument('--max-steps', type=int, default=20)
    a = p.parse_args(argv)
    domain, lock = pick_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    tmp = Path(tempfile.mkdtemp(prefix='bench-bag-'))
    log = open(tmp / 'nodes.log', 'w')
    procs = []
    try:
        recs = [(label, tmp / f'bag{i}', _start('rvmtd_ros.recorder_node',
                                                 {'bag_path': tmp / f'bag{i}', **params},
                                                 f'recorder{i}', env, log))
                for i, (label, params) in enumerate(PROFILES)]
        procs += [r[2] for r in recs]
        procs.append(_start('sim_bridge.simulator_node', {'lockstep': 'true'}, env=env,
                            log=log))
        time.sleep(5.0)  # let the recorders match the simulator before learning starts
        learner = _start('rvmtd_ros.learner_node', {'episodes': a.episodes,
                                                    'max_steps': a.max_steps}, env=env,
                         log=log)
        procs.append(learner)
        learner.wait(timeout=600)
        time.sleep(1.0)
        for pr in procs:
            pr.send_signal(signal.SIGINT)
        for pr in procs:
            pr.wait(timeout=20)
        scans = _messages(recs[0][1])['/scan']
        base = None
        print(f'{a.episodes} episodes of at most {a.max_steps} steps, {scans} scans published')
        print(f'{"bag":>16} {"bytes":>10} {"bytes/scan":>11} {"ratio":>7}')
        for label, bag, _ in recs:
            size = sum(f.stat().st_size for f in bag.iterdir())
            base = base or size
            n = _messages(bag)  # readable
            print(f'{label:>16} {size:>10} {size / scans:>11.0f} {size / base:>7.3f}'
                  f'   ({sum(n.values())} messages)')
    finally:
        for pr in procs:
            if pr.poll() is None:
                pr.kill()
                pr.wait()
        log.close()
        os.close(lock)
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
