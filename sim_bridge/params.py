"""Node parameters declared once from a table, validated at start-up (no rclpy import here)."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Param:
    """One node parameter: its name, default, description and an optional check that
    returns an error message (or ``None``) for a value."""

    name: str
    default: object
    description: str
    check: object = None


def positive(v):
    return None if isinstance(v, (int, float)) and math.isfinite(v) and v > 0 else 'must be > 0'


def non_negative(v):
    return None if isinstance(v, (int, float)) and math.isfinite(v) and v >= 0 else 'must be >= 0'


def unit_interval(v):
    return None if isinstance(v, (int, float)) and 0 <= v <= 1 else 'must be in [0, 1]'


def count(v):
    return None if isinstance(v, int) and not isinstance(v, bool) and v >= 1 \
        else 'must be an integer >= 1'


def one_of(*options):
    return lambda v: None if v in options else f'must be one of {", ".join(options)}'


def declare(node, params, descriptor_type):
    """Declare every parameter on ``node``; return ``{name: value}``.

    :raises ValueError: naming every parameter whose value fails its check.
    """
    for p in params:
        node.declare_parameter(p.name, p.default, descriptor_type(description=p.description))
    cfg = {p.name: node.get_parameter(p.name).value for p in params}
    problems = [f'{p.name}: {p.check(cfg[p.name])} (got {cfg[p.name]!r})'
                for p in params if p.check and p.check(cfg[p.name])]
    if problems:
        raise ValueError('invalid parameters: ' + '; '.join(problems))
    return cfg
