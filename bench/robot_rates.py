"""What bench_train.py --robots measures, from a finished run's files: ROS-free helpers.

- :func:`episode_spans`: each episode's wall-clock start and end, its steps and its robot,
  from the learner's log (the end's time stamp) and ``results.csv`` (its steps and
  ``wall_s``, the episode's own wall time).
- :func:`steady_rate`: compass steps per wall second while every robot has an episode to
  run: from the first episode's start to the end of episode ``E - N + 1``, after which
  robots start going idle (no episode left for them). Steps are spread evenly over each
  episode's span, so a window cuts an episode by the share of its time inside.
- :func:`cpu_shares`: each process's CPU use (fraction of one core) over that window, from
  samples of ``/proc/<pid>/stat`` taken while the run went on; and, from
  ``/proc/<pid>/task/*/schedstat`` (:func:`proc_runqueue_seconds`), how long its threads
  were ready to run but waited for a core: on a loaded machine that is the time the other
  jobs took, beside the time the process waited for messages (asleep).
"""

from __future__ import annotations

import os
import re

_END = re.compile(r'\[(\d+\.\d+)\] \[learner\]: (?:robot_\d+: )?episode (\d+): ')


def episode_spans(log_text, rows):
    """``[(start, end, steps, robot)]`` per episode, in episode order.

    :param log_text: the learner's log. :param rows: ``results.csv`` rows.
    """
    ends = {int(m.group(2)): float(m.group(1)) for m in _END.finditer(log_text)}
    out = []
    for r in rows:
        e = int(r['episode'])
        if e in ends:
            end = ends[e]
            out.append((end - float(r['wall_s']), end, int(r['steps']),
                        int(r.get('robot') or 0)))
    return out


def steady_window(spans, robots):
    """``(t0, t1)``: the first start, and the end of episode ``E - N + 1`` of ``E``."""
    if not spans:
        raise ValueError('no episode finished')
    last = max(0, len(spans) - robots)
    return min(s for s, _, _, _ in spans), spans[last][1]


def steps_within(spans, t0, t1):
    """Compass steps taken in ``[t0, t1]``, each episode's spread evenly over its span."""
    total = 0.0
    for s, e, n, _ in spans:
        if e <= s:
            total += n if t0 <= e <= t1 else 0
            continue
        overlap = max(0.0, min(e, t1) - max(s, t0))
        total += n * overlap / (e - s)
    return total


def steady_rate(spans, robots):
    """``(compass steps per wall second, t0, t1)`` over :func:`steady_window`."""
    t0, t1 = steady_window(spans, robots)
    return steps_within(spans, t0, t1) / (t1 - t0), t0, t1


def proc_cpu_seconds(pid):
    """User + system CPU seconds of process ``pid`` so far (``None`` if it is gone)."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def proc_runqueue_seconds(pid):
    """Seconds the threads of process ``pid`` have so far spent ready to run but waiting for
    a core, summed over its threads (``None`` if it is gone or the kernel keeps no
    schedstat). Threads that ended are not counted."""
    total = 0.0
    try:
        tasks = os.listdir(f'/proc/{pid}/task')
        for tid in tasks:
            try:
                with open(f'/proc/{pid}/task/{tid}/schedstat') as f:
                    total += int(f.read().split()[1]) * 1e-9  # on cpu, waiting, slices (ns)
            except FileNotFoundError:
                continue  # a thread that ended meanwhile
    except OSError:
        return None
    return total


def machine_idle_seconds():
    """Idle CPU seconds of the whole machine so far, summed over its cores (``/proc/stat``:
    idle and iowait)."""
    with open('/proc/stat') as f:
        fields = f.readline().split()
    return (int(fields[4]) + int(fields[5])) / os.sysconf('SC_CLK_TCK')


def cpu_shares(samples, t0, t1):
    """``{name: fraction of one core}`` over ``[t0, t1]``.

    :param samples: ``[(wall time, {name: cpu seconds})]`` in time order.
    """
    def at(name, t):
        pts = [(ts, v[name]) for ts, v in samples if name in v]
        if not pts:
            return None
        if t <= pts[0][0]:
            return pts[0][1]
        for (ta, va), (tb, vb) in zip(pts, pts[1:]):
            if ta <= t <= tb:
                return va + (vb - va) * (t - ta) / (tb - ta) if tb > ta else vb
        return pts[-1][1]
    names = sorted({n for _, v in samples for n in v})
    out = {}
    for n in names:
        a, b = at(n, t0), at(n, t1)
        if a is not None and b is not None and t1 > t0:
            out[n] = (b - a) / (t1 - t0)
    return out
