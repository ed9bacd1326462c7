"""Node parameters declared once from a table, validated at start-up (no rclpy import here).

A table may be written out (:class:`Param`) or derived from a typed configuration
(:func:`config_params`, see :mod:`rvmtd_core.config`), so that a node's parameter and the
headless option of the same name share one default and one check.
"""

from __future__ import annotations

from dataclasses import dataclass

from rvmtd_core import config
from rvmtd_core.config import count, non_negative, one_of, positive, unit_interval

__all__ = ['Param', 'config_params', 'declare', 'count', 'non_negative', 'one_of', 'positive',
           'unit_interval']


@dataclass(frozen=True)
class Param:
    """One node parameter: its name, default, description and an optional check that
    returns an error message (or ``None``) for a value."""

    name: str
    default: object
    description: str
    check: object = None


def config_params(cls, defaults=None, only=None):
    """:class:`Param` entries for the fields of the configuration class ``cls`` (all, or
    those named in ``only``), with the defaults of ``defaults`` (an instance) or ``cls``'s."""
    base = defaults if defaults is not None else cls()
    return tuple(Param(name, getattr(base, name), doc, check)
                 for name, _, doc, check, _ in config.fields(cls)
                 if only is None or name in only)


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
