"""``rvmtd-train``: one command that trains over ROS 2 and leaves everything in one folder.

    rvmtd-train --world s1 --method rvmtd --episodes 100 --seed 0 --out runs/s1

Starts the simulator (lockstep), the learner and the recorder as separate processes in a
ROS domain of their own (localhost only), forwards Ctrl-C to them and ends every one. In
``--out`` it leaves ``results.csv``, ``summary.json``, ``fig4.png`` (mean return over the
last 100 episodes), ``fig5.png`` (greedy trajectories of the learned model), the bag
(``bag/``), the model (``model.npz``), the run's settings (``run.json``) and the nodes'
logs (``logs/``). Rerunning into the same folder resumes from its model.

Stopping and resuming:

- Ctrl-C (SIGINT), SIGTERM and SIGHUP stop the nodes cleanly (the learner saves its model,
  the recorder closes its bag) and still summarise; a second Ctrl-C only says that the run
  is stopping. SIGINT works even when the shell started ``rvmtd-train`` with it ignored.
- The nodes die with ``rvmtd-train``: each is started with ``PR_SET_PDEATHSIG`` (SIGTERM),
  so the kernel stops them however their parent ends, kill -9 included.
- One run per output folder: ``rvmtd-train.lock`` in ``--out`` is held (``flock``) by the
  run and its nodes; the kernel releases it when the last of them ends, so a dead run
  never leaves it stuck.
- A resume must use the settings in ``run.json`` (method, world, steps per episode, seed);
  a different one is refused, naming it. A folder with results but no model is refused
  rather than numbering episodes from 1 again.
- A simulator that dies (kill -9, a crash) is restarted and the learner carries on; a
  recorder that dies leaves the run going without a bag.

Many robots: ``--robots N`` trains N robots at once, each running its own episodes, every
transition going into the one model (results rows carry the ``robot``); ``--simulators K``
spreads them over K simulator processes (one per core), of which one that dies is
restarted while the robots of the others go on. A resume may use another ``--robots``.
``--shared-world`` puts the robots in one world, where they are obstacles to each other (one
simulator process only).
"""

from __future__ import annotations

import argparse
import csv
import ctypes
import fcntl
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time

from rvmtd_core.experiment import add_figures
from rvmtd_core.persistence import atomic_write_bytes, load_model
from rvmtd_core.presets import METHODS
from rvmtd_core.results import read_results, read_results_strict, summarise
from rvmtd_core.threads import limit_blas_threads
from rvmtd_ros.task import NavigationConfig
from sim_bridge.maps import MapError
from sim_bridge.worlds import load_world

#: The settings of a run that a resume must repeat (``run.json``).
SETTINGS = ('method', 'world', 'max_steps', 'seed')
#: Valid ``ROS_DOMAIN_ID`` values: above 232 the DDS ports pass 65535 (ROS 2's own limit).
DOMAIN_MAX = 232
#: Domains a random pick is drawn from: those whose DDS ports lie outside Linux's ephemeral
#: port range (32768-60999), as ROS 2's documentation advises, without 0 (everyone's default).
RANDOM_DOMAINS = tuple(range(1, 102)) + tuple(range(215, DOMAIN_MAX + 1))
LOCK_NAME = 'rvmtd-train.lock'
MAX_SIMULATOR_RESTARTS = 10
_PR_SET_PDEATHSIG = 1


class TrainError(Exception):
    """A problem with the user's input or folder: printed as one line, exit code 2."""


def _say(text, err=False):
    """Print, but never fail: after SIGHUP the terminal may be gone."""
    try:
        print(text, file=sys.stderr if err else sys.stdout, flush=True)
    except (OSError, ValueError):
        pass


# ---------------------------------------------------------------------- child processes
def _die_with_parent(parent_pid):
    """A ``preexec_fn``: ask the kernel to SIGTERM the child when its parent ends.

    Chosen over a watchdog thread in each node: it needs nothing from the nodes, acts at
    once (no polling), and covers kill -9 of the parent, which no handler in it can. The
    nodes take SIGTERM as Ctrl-C, so they still save the model and close the bag.
    """
    libc = ctypes.CDLL(None, use_errno=True)  # loaded before the fork: safe in the child

    def preexec():
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        if os.getppid() != parent_pid:  # the parent died before prctl took effect
            os._exit(1)
    return preexec


def _node(module, params, log_path, env, keep_fds=(), name=None):
    cmd = [sys.executable, '-m', module, '--ros-args']
    if name:
        cmd += ['-r', f'__node:={name}']
    for k, v in params.items():
        cmd += ['-p', f'{k}:={v}']
    log = open(log_path, 'a')
    return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                            start_new_session=True, pass_fds=tuple(keep_fds),
                            preexec_fn=_die_with_parent(os.getpid())), log


def _stop(procs, timeout=8.0):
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


def _last_line(path):
    try:
        with open(path, errors='replace') as f:
            lines = [ln.strip() for ln in f if ln.strip()]
    except OSError:
        return ''
    return lines[-1] if lines else ''


# ---------------------------------------------------------------------- locks and domains
def _try_lock(path, what):
    """Open ``path`` (created if need be, readable by all) and ``flock`` it.

    :return: the locked file descriptor, or ``None`` if someone else holds the lock.
    """
    while True:
        try:
            fd = os.open(path, os.O_RDONLY)
            break
        except FileNotFoundError:
            try:
                fd = os.open(path, os.O_RDONLY | os.O_CREAT | os.O_EXCL, 0o666)
                try:
                    os.fchmod(fd, 0o666)  # others on the host lock it too
                except OSError:
                    pass
                break
            except FileExistsError:
                continue
        except OSError as exc:
            raise TrainError(f'cannot open the {what} lock {path}: {exc.strerror}') from exc
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        return None
    return fd


def lock_out(out):
    """Lock the output folder for this run.

    :return: the lock's file descriptor (pass it to the nodes: the lock lasts until the
        last process holding it ends).
    :raises TrainError: if another run holds it.
    """
    path = os.path.join(out, LOCK_NAME)
    fd = _try_lock(path, 'output folder')
    if fd is None:
        try:
            with open(path) as f:
                holder = f.read().strip() or 'unknown'
        except OSError:
            holder = 'unknown'
        raise TrainError(f'{out} is in use by another rvmtd-train run (pid {holder}, or its '
                         f'nodes still shutting down); wait for it to end or give another '
                         f'--out')
    try:
        with open(path, 'w') as f:
            f.write(f'{os.getpid()}\n')
    except OSError as exc:
        os.close(fd)
        raise TrainError(f'cannot write the lock {path}: {exc.strerror}') from exc
    return fd


def domain_id_arg(text):
    """argparse type of ``--domain-id``: an integer in 0..232."""
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or not 0 <= value <= DOMAIN_MAX:
        raise argparse.ArgumentTypeError(
            f'must be an integer in 0..{DOMAIN_MAX} (the ROS 2 domain range), got {text!r}')
    return value


def pick_domain(requested=None, lock_dir=None, rng=None):
    """The ROS domain of a run, locked on this host so no two rvmtd-train runs share one.

    :param requested: the user's ``--domain-id``; ``None``: a random free one of
        :data:`RANDOM_DOMAINS`.
    :param lock_dir: folder of the per-domain lock files (default: the temporary folder).
    :return: ``(domain, lock_fd)``.
    :raises TrainError: if the requested domain is in use by another run, or all are.
    """
    lock_dir = lock_dir or tempfile.gettempdir()

    def lock(d):
        return _try_lock(os.path.join(lock_dir, f'rvmtd-ros-domain-{d}.lock'), 'ROS domain')
    if requested is not None:
        fd = lock(requested)
        if fd is None:
            raise TrainError(f'--domain-id {requested}: another rvmtd-train run on this host '
                             f'uses that domain, and their messages would mix; give another '
                             f'or leave it out for a free one')
        return requested, fd
    candidates = list(RANDOM_DOMAINS)
    (rng or random.SystemRandom()).shuffle(candidates)
    for d in candidates:
        fd = lock(d)
        if fd is not None:
            return d, fd
    raise TrainError('every ROS domain is in use by rvmtd-train runs on this host')


# ---------------------------------------------------------------------- the folder
def check_results(path):
    """:func:`rvmtd_core.results.read_results_strict`, its errors as :class:`TrainError`."""
    try:
        return read_results_strict(path)
    except ValueError as exc:
        raise TrainError(str(exc)) from None


def run_settings(args):
    """The settings a resume must repeat; a world file by its absolute path."""
    world = args.world
    if os.path.exists(world):
        world = os.path.abspath(world)
    return {'method': args.method, 'world': world, 'max_steps': args.max_steps,
            'seed': args.seed}


def check_resume(out, settings, rows):
    """Refuse a resume that would mix runs; write ``run.json`` at a first start.

    :raises TrainError: naming every setting that differs from the saved run's, or a
        folder whose results have no model to continue.
    """
    run_path = os.path.join(out, 'run.json')
    model = os.path.join(out, 'model.npz')
    saved = None
    if os.path.exists(run_path):
        try:
            with open(run_path) as f:
                saved = json.load(f)
            if not isinstance(saved, dict):
                raise ValueError('not a JSON object')
        except (OSError, ValueError) as exc:
            raise TrainError(f'{run_path}: unreadable run settings: {exc}') from exc
    elif os.path.exists(model):  # a folder from before run.json: the model knows its method
        try:
            learner, _ = load_model(model)
        except (OSError, ValueError) as exc:
            raise TrainError(str(exc)) from exc
        saved = {'method': learner.method}
    if saved is not None:
        diff = [f'--{k.replace("_", "-")} {saved[k]} (this run: {settings[k]})'
                for k in SETTINGS if k in saved and saved[k] != settings[k]]
        if diff:
            raise TrainError(f'{out} holds a run with other settings: {", ".join(diff)}; '
                             f'resume with those, or give another --out')
    if rows and not os.path.exists(model):
        raise TrainError(f'{out} has {len(rows)} episode(s) in results.csv but no model.npz to '
                         f'continue them; give another --out (or move results.csv away)')
    if saved is None or set(saved) != set(SETTINGS):
        atomic_write_bytes(run_path, lambda f: f.write(
            json.dumps(settings, indent=2).encode()))


def prepare_out(out):
    """Create ``--out`` (and ``logs/``), or say clearly why not."""
    if os.path.exists(out) and not os.path.isdir(out):
        raise TrainError(f'--out {out}: is a file, not a folder')
    try:
        os.makedirs(os.path.join(out, 'logs'), exist_ok=True)
    except OSError as exc:
        raise TrainError(f'--out {out}: cannot create the folder: {exc.strerror}') from exc
    try:  # a probe write: found now, not when the first episode's results are saved
        with tempfile.TemporaryFile(dir=out) as f:
            f.write(b'probe')
            f.flush()
            os.fsync(f.fileno())
    except OSError as exc:
        raise TrainError(f'--out {out}: the folder is not writable: {exc.strerror}') from exc


# ---------------------------------------------------------------------- the command
def spread(robots, simulators):
    """``[(robot_offset, robots)]`` of each simulator process: the robots in contiguous runs,
    as even as they go (5 over 2: robots 0-2 and 3-4)."""
    out, offset = [], 0
    for j in range(simulators):
        n = robots // simulators + (j < robots % simulators)
        out.append((offset, n))
        offset += n
    return out


def simulator_params(args, layout, j, restarts):
    """The parameters of simulator process ``j`` of ``layout`` (:func:`spread`), started for
    the ``restarts``-th time (each start draws other resets)."""
    seed = args.seed if args.seed < 0 else args.seed + restarts
    offset, n = layout[j]
    params = {'world': args.world, 'lockstep': 'true', 'seed': seed}
    if args.robots > 1:
        params.update({'robots': n, 'robot_offset': offset, 'bare_names': 'false',
                       'publish_clock': 'true' if j == 0 else 'false'})
    if args.shared_world:
        params['shared_world'] = 'true'
    return params


def build_parser():
    p = argparse.ArgumentParser(prog='rvmtd-train', description=__doc__.split('\n')[0])
    p.add_argument('--world', default='s1', help='s1, s2 or a task YAML')
    p.add_argument('--method', default='rvmtd', choices=METHODS)
    p.add_argument('--episodes', type=int, default=100)
    p.add_argument('--seed', type=int, default=0)
    p.add_argument('--max-steps', type=int, default=NavigationConfig.max_steps)
    p.add_argument('--out', default='runs/train')
    p.add_argument('--domain-id', type=domain_id_arg, default=None,
                   help=f'ROS_DOMAIN_ID for the run, 0..{DOMAIN_MAX} (default: a random one '
                        f'no other rvmtd-train run on this host uses)')
    p.add_argument('--no-bag', action='store_true', help='do not record a bag')
    p.add_argument('--bag-profile', default='full', choices=('full', 'light'),
                   help="recorder profile: 'full' records every topic (the sonar as "
                        "sonar_ring), 'light' every topic but the sonar and odom, and the "
                        "scan every 5th control period")
    p.add_argument('--robots', type=int, default=1,
                   help='robots trained at once, each with its own episodes, all feeding the '
                        'one model (topics under robot_<k>/ when more than one)')
    p.add_argument('--simulators', type=int, default=1,
                   help='simulator processes the robots are spread over (at most --robots); '
                        'one that dies is restarted while the others go on')
    p.add_argument('--shared-world', action='store_true',
                   help='the robots in one world, where they are obstacles to each other '
                        '(the shared_world simulator parameter; needs --simulators 1)')
    p.add_argument('--time-limit', type=float, default=None,
                   help='stop after this many seconds (the episode in progress is dropped, '
                        'every finished one is kept), then summarise')
    return p


class _Stop(BaseException):
    """A stop signal (SIGTERM, SIGHUP) taken like Ctrl-C."""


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
    if args.max_steps < 1:
        print('rvmtd-train: error: --max-steps must be >= 1', file=sys.stderr)
        return 2
    if args.robots < 1:
        print('rvmtd-train: error: --robots must be >= 1', file=sys.stderr)
        return 2
    if not 1 <= args.simulators <= args.robots:
        print(f'rvmtd-train: error: --simulators must be in 1..--robots ({args.robots}), got '
              f'{args.simulators}', file=sys.stderr)
        return 2
    if args.shared_world and args.simulators != 1:
        print(f'rvmtd-train: error: --shared-world needs --simulators 1 (one world is one '
              f'simulator process), got --simulators {args.simulators}', file=sys.stderr)
        return 2
    stopping = []

    def raise_stop(signum, frame):
        stopping.append(signum)
        _set_handlers(already_stopping)  # a second signal must not interrupt the stopping
        raise _Stop(signum)

    def already_stopping(signum, frame):
        stopping.append(signum)
        _say('rvmtd-train: already stopping; the nodes are saving and closing', err=True)

    # SIGINT raises even if the shell that started us ignored it (background jobs do)
    previous = {s: signal.signal(s, raise_stop)
                for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)}
    fds = []
    try:
        return _run(args, fds, stopping, already_stopping)
    except TrainError as exc:
        _say(f'rvmtd-train: error: {exc}', err=True)
        return 2
    except _Stop:  # a signal before the nodes started
        return 128 + stopping[0]
    finally:
        for fd in fds:
            os.close(fd)
        for s, h in previous.items():
            signal.signal(s, h)


def _run(args, fds, stopping, already_stopping):
    limit_blas_threads()
    out = os.path.abspath(args.out)
    prepare_out(out)
    fds.append(lock_out(out))
    results = os.path.join(out, 'results.csv')
    model = os.path.join(out, 'model.npz')
    rows = check_results(results)
    check_resume(out, run_settings(args), rows)
    done_before = len(rows)
    if done_before >= args.episodes:
        _say(f'{out} has {done_before} episodes already (--episodes {args.episodes}): '
             f'nothing to train')
        return _finish(out, results, model, None, args, None)
    domain, domain_fd = pick_domain(args.domain_id)
    fds.append(domain_fd)
    env = dict(os.environ)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env['ROS_DOMAIN_ID'] = str(domain)
    env['RVMTD_TRAIN_OUT'] = out  # marks the run's processes
    env.setdefault('ROS_LOG_DIR', os.path.join(out, 'logs', 'ros'))
    bag = os.path.join(out, 'bag')
    if os.path.exists(bag):
        bag = os.path.join(out, f'bag_{time.strftime("%Y%m%d-%H%M%S")}')
    logs = os.path.join(out, 'logs')
    procs = []
    signum = None
    t0 = time.monotonic()

    many = args.robots > 1
    layout = spread(args.robots, args.simulators)
    robots = {} if not many else {'robots': args.robots, 'bare_names': 'false'}

    def sim_log(j):
        return os.path.join(logs, 'simulator.log' if len(layout) == 1 else f'simulator_{j}.log')

    def simulator(j, restarts):
        return _node('sim_bridge.simulator_node', simulator_params(args, layout, j, restarts),
                     sim_log(j), env, fds, name=None if len(layout) == 1 else f'simulator_{j}')
    try:
        recorder = None
        if not args.no_bag:
            recorder = _node('rvmtd_ros.recorder_node',
                             {'bag_path': bag, 'profile': args.bag_profile, **robots},
                             os.path.join(logs, 'recorder.log'), env, fds)
            procs.append(recorder)
        sims = [simulator(j, 0) for j in range(len(layout))]
        procs.extend(sims)
        if recorder is not None:
            recorder = _wait_recording(recorder, procs, logs)
        learner = _node('rvmtd_ros.learner_node', {
            'world': args.world, 'method': args.method, 'episodes': args.episodes,
            'max_steps': args.max_steps, 'seed': args.seed, 'model_path': model,
            'results_path': results, **robots}, os.path.join(logs, 'learner.log'), env, fds)
        procs.append(learner)
        where = '' if not many else (f', {args.robots} robots in {len(layout)} simulator '
                                     f'process{"es" if len(layout) > 1 else ""}'
                                     + (', one shared world' if args.shared_world else ''))
        _say(f'training {args.method} on {args.world} for {args.episodes} episodes'
             f'{where} (ROS_DOMAIN_ID={domain}); logs in {logs}')
        last = -1
        restarts = [0] * len(layout)
        while learner[0].poll() is None:
            time.sleep(1.0)
            if args.time_limit and time.monotonic() - t0 > args.time_limit:
                _say(f'time limit of {args.time_limit:.0f} s reached: stopping')
                break
            try:
                rows = read_results(results)
            except (ValueError, OSError, UnicodeDecodeError, csv.Error):
                rows = []
            n = len(rows) - done_before
            if n != last and n > 0:
                tail = rows[-min(n, 10):]
                mean = sum(float(r['return']) for r in tail) / len(tail)
                per = ''
                if many:
                    runs = [r.get('robot') for r in rows[done_before:]]
                    per = '; per robot ' + ' '.join(
                        str(runs.count(str(k))) for k in range(args.robots))
                _say(f'  episode {n + done_before}/{args.episodes}: mean return of the last '
                     f'{len(tail)} {mean:.1f}  ({time.monotonic() - t0:.0f} s{per})')
                last = n
            if recorder is not None and recorder[0].poll() is not None:
                _say(f'rvmtd-train: the recorder exited (code {recorder[0].returncode}: '
                     f'{_last_line(os.path.join(logs, "recorder.log"))}); training carries '
                     f'on without a bag', err=True)
                recorder[1].close()
                procs.remove(recorder)
                recorder = None
            for j, sim in enumerate(sims):
                if sim[0].poll() is None:
                    continue
                code = sim[0].returncode
                which = 'the simulator' if len(layout) == 1 else f'simulator {j}'
                if code == 2 or restarts[j] >= MAX_SIMULATOR_RESTARTS:
                    raise RuntimeError(f'{which} exited with code {code} '
                                       f'({_last_line(sim_log(j))})')
                restarts[j] += 1
                sim[1].close()
                procs.remove(sim)
                offset, n = layout[j]
                theirs = '' if not many else (
                    f' (robot_{offset}' + (f'..robot_{offset + n - 1}' if n > 1 else '') +
                    '; the other robots go on)')
                _say(f'rvmtd-train: {which} exited (code {code}); restarting it '
                     f'({restarts[j]} of at most {MAX_SIMULATOR_RESTARTS}){theirs}; the '
                     f'learner carries on when it is back', err=True)
                with open(sim_log(j), 'a') as f:
                    f.write(f'--- rvmtd-train: simulator exited with code {code}; '
                            f'restart {restarts[j]}\n')
                sims[j] = simulator(j, restarts[j])
                procs.insert(len(procs) - 1, sims[j])
        if learner[0].poll() is not None and learner[0].returncode != 0:
            raise RuntimeError(f'the learner exited with code {learner[0].returncode} '
                               f'({_last_line(os.path.join(logs, "learner.log"))}); see '
                               f'{logs}/learner.log')
    except _Stop as exc:
        _set_handlers(already_stopping)
        signum = exc.args[0]
        _say(f'\n{signal.Signals(signum).name}: stopping the nodes (the model keeps every '
             f'finished episode)', err=True)
    except RuntimeError as exc:
        _set_handlers(already_stopping)
        _say(f'rvmtd-train: error: {exc}', err=True)
        _stop(procs)
        return 1
    finally:
        _set_handlers(already_stopping)
        _stop(procs)
    return _finish(out, results, model, bag, args, signum)


def _wait_recording(recorder, procs, logs, timeout=30.0):
    """Wait until the recorder receives the simulator's messages, so that the bag holds the
    first episode too (discovery takes seconds on a busy host; a lockstep episode can be
    shorter). :return: the recorder, or ``None`` if it exited."""
    from rvmtd_ros.recorder_node import READY

    path = os.path.join(logs, 'recorder.log')
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if recorder[0].poll() is not None:
            _say(f'rvmtd-train: the recorder exited (code {recorder[0].returncode}: '
                 f'{_last_line(path)}); training carries on without a bag', err=True)
            recorder[1].close()
            procs.remove(recorder)
            return None
        try:
            with open(path, errors='replace') as f:
                if READY in f.read():
                    return recorder
        except OSError:
            pass
        time.sleep(0.1)
    _say(f'rvmtd-train: the recorder has received nothing in {timeout:.0f} s; starting the '
         f'learner anyway', err=True)
    return recorder


def _set_handlers(handler):
    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(s, handler)


def _evaluate(world, model):
    """The greedy policy's rollouts from the evaluation starts (with paths) and their
    figures (:func:`rvmtd_ros.experiment.greedy_figures`), printed; ``(None, None)`` if the
    model cannot be evaluated."""
    from rvmtd_ros.evaluate import evaluate_greedy
    from rvmtd_ros.experiment import greedy_figures

    try:
        learner, _ = load_model(model)
        ev = evaluate_greedy(learner, world, keep_paths=True)
    except (ValueError, OSError) as exc:
        _say(f'rvmtd-train: no greedy evaluation: {exc}', err=True)
        return None, None
    f = greedy_figures(ev)
    ratio = f['greedy_steps_over_optimal']
    _say(f'greedy policy from {f["greedy_starts"]} evaluation starts: reaches the goal from '
         f'{f["greedy_reach"]:.0%}, in {"-" if ratio is None else f"{ratio:.2f}"} x the '
         f'fewest compass steps on average where it does, within 10% of them from '
         f'{f["greedy_within_10pct"]:.0%}')
    return ev, f


def _finish(out, results, model, bag, args, signum):
    from rvmtd_ros.plot import fig4, fig5

    code = 0 if signum is None else 128 + signum
    if not os.path.exists(results):
        _say('no episode finished; nothing to summarise', err=True)
        return code or 1
    try:
        rows = check_results(results)
    except TrainError as exc:
        _say(f'rvmtd-train: no summary: {exc}', err=True)
        return code or 1
    summary = summarise(rows)
    ev = None
    if signum is None and os.path.exists(model):
        ev, figures = _evaluate(args.world, model)
        if ev is not None:
            for entry in summary.values():
                add_figures(entry, {int(args.seed): figures})
    atomic_write_bytes(os.path.join(out, 'summary.json'),
                       lambda f: f.write(json.dumps(summary, indent=2).encode()))
    paths = [fig4([results], os.path.join(out, 'fig4.png'))]
    if signum is not None and os.path.exists(model):
        # greedy rollouts take tens of seconds: not when the user wants the run to end
        _say(f'rvmtd-train: fig5 skipped on {signal.Signals(signum).name}; make it with: '
             f'rvmtd-plot fig5 --world {args.world} --model {model} '
             f'--out {os.path.join(out, "fig5.png")}', err=True)
    elif ev is not None:
        try:
            paths.append(fig5(args.world, os.path.join(out, 'fig5.png'), evaluation=ev))
        except (ValueError, OSError) as exc:
            _say(f'rvmtd-train: no fig5: {exc}', err=True)
    _say(f'results: {results}\nsummary: {os.path.join(out, "summary.json")}')
    for p in paths:
        _say(f'plot:    {p}')
    _say(f'model:   {model}')
    if bag and os.path.exists(bag):
        _say(f'bag:     {bag}')
    return code


if __name__ == '__main__':
    sys.exit(main())
