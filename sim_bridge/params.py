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


def markdown_table(params):
    """The parameters as a Markdown table (name, default, meaning), as docs/NODES.md shows
    them: ``python -m sim_bridge.params`` prints every node's."""
    def show(v):
        if isinstance(v, bool):
            return str(v).lower()
        if isinstance(v, str):
            return f'`{v}`' if v else 'empty'
        if isinstance(v, float) and v != v:
            return 'NaN'
        return str(v)
    lines = ['| parameter | default | meaning |', '| --- | --- | --- |']
    for p in params:
        lines.append(f'| `{p.name}` | {show(p.default)} | {p.description.replace("|", "/")} |')
    return '\n'.join(lines)


def node_tables():
    """``{node: Markdown table}`` of the package's three nodes."""
    from rvmtd_ros import learner_node, recorder_node
    from sim_bridge import simulator_node

    return {'simulator': markdown_table(simulator_node.PARAMS),
            'learner': markdown_table(learner_node.PARAMS),
            'recorder': markdown_table(recorder_node.PARAMS)}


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


if __name__ == '__main__':
    for name, table in node_tables().items():
        print(f'{name}:\n\n{table}\n')
