"""Input checks shared by the core: each error names the input and what was wrong."""

from __future__ import annotations

import numpy as np


def check_finite(name, value):
    arr = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f'{name} must be finite, got {value!r}')
    return arr


def check_positive(name, value):
    arr = check_finite(name, value)
    if np.any(arr <= 0):
        raise ValueError(f'{name} must be > 0, got {value!r}')
    return arr


def check_unit_interval(name, value, *, open_low=False, open_high=False):
    v = float(check_finite(name, value))
    low_ok = v > 0 if open_low else v >= 0
    high_ok = v < 1 if open_high else v <= 1
    if not (low_ok and high_ok):
        lo = '(' if open_low else '['
        hi = ')' if open_high else ']'
        raise ValueError(f'{name} must be in {lo}0, 1{hi}, got {value!r}')
    return v


def check_state(name, state, n_dims):
    s = np.asarray(state, dtype=float).reshape(-1)
    if s.size != n_dims:
        raise ValueError(f'{name} must have {n_dims} components, got {s.size}')
    if not np.all(np.isfinite(s)):
        raise ValueError(f'{name} must be finite, got {s.tolist()}')
    return s


def check_reward(reward):
    r = float(reward)
    if not np.isfinite(r):
        raise ValueError(f'reward must be finite, got {reward!r}')
    return r
