"""Results files: one row per episode in ``results.csv``, and their summary.

``results.csv`` has the columns :data:`RESULT_COLUMNS` (``robot``: which of several robots
sharing one learner ran the episode; files from before it have no such column and read as
before); ``rvmtd-experiment`` rewrites it
atomically after each seed (:func:`write_results`), the learner node appends a row per
episode and syncs it (:func:`append_result`); both read it back with :func:`read_results`.
"""

from __future__ import annotations

import csv
import io
import math
import os

import numpy as np
from rvmtd_core.persistence import atomic_write_bytes

RESULT_COLUMNS = ('method', 'env', 'seed', 'episode', 'steps', 'return', 'dictionary_size',
                  'relevance_vectors', 'wall_s', 'epsilon', 'outcome', 'greedy_steps',
                  'greedy_return', 'robot')


def read_results(path):
    if not os.path.exists(path):
        return []
    with open(path, newline='') as f:
        reader = csv.DictReader(f)
        missing = set(RESULT_COLUMNS[:9]) - set(reader.fieldnames or ())
        if missing:
            raise ValueError(f'{path}: not a results file, missing columns {sorted(missing)}')
        return list(reader)


def read_results_strict(path):
    """Read a one-run ``results.csv`` (one seed, episodes 1, 2, 3, ...) strictly.

    :return: its rows (empty if there is no file).
    :raises ValueError: naming the file and line of the first one that is not a result row,
        or whose episode number does not follow the one before.
    """
    if not os.path.exists(path):
        return []
    try:
        with open(path, 'rb') as f:
            raw = f.read()
    except OSError as exc:
        raise ValueError(f'{path}: cannot read: {exc.strerror}') from exc
    lines = raw.splitlines()
    for i, line in enumerate(lines, 1):
        try:
            line.decode('utf-8')
        except UnicodeDecodeError:
            raise ValueError(f'{path}, line {i}: not text (a corrupt results file?)') from None
    try:
        rows = read_results(path)
    except (ValueError, csv.Error) as exc:
        raise ValueError(str(exc) if str(exc).startswith(path) else f'{path}: {exc}') from exc
    prev = 0
    for i, row in enumerate(rows, 2):
        if 'robot' in row and row['robot'] is None:
            row['robot'] = ''  # a row written without the newest, optional column
        if None in row or any(v is None for v in row.values()):
            raise ValueError(f'{path}, line {i}: wrong number of fields')
        try:
            episode = int(row['episode'])
            int(row['steps'])
            ret = float(row['return'])
        except (TypeError, ValueError):
            raise ValueError(f'{path}, line {i}: episode, steps or return is not a number '
                             f'({row["episode"]!r}, {row["steps"]!r}, {row["return"]!r})'
                             ) from None
        if not math.isfinite(ret):
            raise ValueError(f'{path}, line {i}: return {row["return"]!r} is not finite')
        if episode != prev + 1:
            raise ValueError(f'{path}, line {i}: episode {episode} after episode {prev}; '
                             f'episodes must be numbered 1, 2, 3, ...')
        prev = episode
    return rows


def write_results(path, rows):
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=RESULT_COLUMNS, extrasaction='ignore')
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_bytes(path, lambda f: f.write(buf.getvalue().encode()))


def append_result(path, row):
    """Append one row (missing columns left empty) to the results file at ``path``, with a
    header if the file is new, and sync it to disk before returning."""
    new = not os.path.exists(path)
    columns = RESULT_COLUMNS if new else (_header(path) or RESULT_COLUMNS)
    row = {k: ('' if row.get(k) is None else row.get(k)) for k in columns}
    with open(path, 'a', newline='') as f:
        # an older file's own columns, so its rows stay aligned with its header
        w = csv.DictWriter(f, fieldnames=columns, extrasaction='ignore')
        if new:
            w.writeheader()
        w.writerow(row)
        f.flush()
        os.fsync(f.fileno())


def _header(path):
    """The columns of the results file at ``path`` (``None`` if it has no header)."""
    with open(path, newline='') as f:
        first = next(csv.reader(f), None)
    return tuple(first) if first else None


def merge_rows(old, new):
    """Replace the old rows of every (method, env, seed) present in ``new``."""
    keys = {(r['method'], r['env'], str(r['seed'])) for r in new}
    kept = [r for r in old if (r['method'], r['env'], str(r['seed'])) not in keys]
    return kept + new


def _first_solved(episodes_rows, solved):
    for r in episodes_rows:
        if r['greedy_steps'] not in ('', None):
            if solved(int(r['greedy_steps']), float(r['greedy_return'])):
                return int(r['episode'])
    return None


def summarise(rows, get_preset=None):
    """Per (env, method): final figures and episodes until the greedy policy is solved.

    :param get_preset: ``get_preset(env)`` gives the task's preset (for its ``solved``
        rule), or raises for an env it does not know; default the core's."""
    if get_preset is None:
        from rvmtd_core.presets import get_preset
    out = {}
    groups = {}
    for r in rows:
        groups.setdefault((r['env'], r['method']), {}).setdefault(str(r['seed']), []).append(r)
    for (env, method), seeds in sorted(groups.items()):
        try:
            preset = get_preset(env)
        except Exception:  # an env name from an older file that no longer resolves
            preset = None
        per_seed = []
        for seed, rs in sorted(seeds.items()):
            rs = sorted(rs, key=lambda r: int(r['episode']))
            last = rs[-min(10, len(rs)):]
            solved_at = _first_solved(rs, preset.solved) if preset and preset.solved else None
            evals = [r for r in rs if r['greedy_steps'] not in ('', None)][-10:]
            stable = (float(np.mean([preset.solved(int(r['greedy_steps']),
                                                   float(r['greedy_return'])) for r in evals]))
                      if evals and preset and preset.solved else None)
            per_seed.append({
                'seed': int(seed), 'episodes': len(rs),
                'mean_steps_last10': float(np.mean([float(r['steps']) for r in last])),
                'mean_return_last10': float(np.mean([float(r['return']) for r in last])),
                'dictionary_size': int(rs[-1]['dictionary_size']),
                'relevance_vectors': None if rs[-1]['relevance_vectors'] in ('', None)
                else int(rs[-1]['relevance_vectors']),
                'wall_s_per_episode': float(np.mean([float(r['wall_s']) for r in rs])),
                'episodes_to_solved': solved_at,
                'greedy_solved_last10': stable,
            })
        solved = [p['episodes_to_solved'] for p in per_seed if p['episodes_to_solved']]
        rv = [p['relevance_vectors'] for p in per_seed if p['relevance_vectors'] is not None]
        stable = [p['greedy_solved_last10'] for p in per_seed
                  if p['greedy_solved_last10'] is not None]
        out[f'{env}/{method}'] = {
            'env': env, 'method': method, 'seeds': len(per_seed),
            'mean_steps_last10': float(np.mean([p['mean_steps_last10'] for p in per_seed])),
            'mean_return_last10': float(np.mean([p['mean_return_last10'] for p in per_seed])),
            'dictionary_size': float(np.mean([p['dictionary_size'] for p in per_seed])),
            'relevance_vectors': float(np.mean(rv)) if rv else None,
            'wall_s_per_episode': float(np.mean([p['wall_s_per_episode'] for p in per_seed])),
            'seeds_solved': len(solved),
            'median_episodes_to_solved': float(np.median(solved)) if solved else None,
            'greedy_solved_last10': float(np.mean(stable)) if stable else None,
            'per_seed': per_seed,
        }
    return out
