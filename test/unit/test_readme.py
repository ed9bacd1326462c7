"""The nodes' parameter reference (docs/NODES.md) is the nodes' own declarations, and the
README points to it."""

import os

from sim_bridge.params import node_tables

ROOT = os.path.join(os.path.dirname(__file__), '..', '..')


def _read(name):
    with open(os.path.join(ROOT, name)) as f:
        return f.read()


def test_the_node_reference_shows_every_node_parameter_with_its_default():
    text = _read(os.path.join('docs', 'NODES.md'))
    for node, table in node_tables().items():
        assert table in text, f'docs/NODES.md: the {node} parameter table is out of date; ' \
                              f'paste it from `python -m sim_bridge.params`'


def test_the_readme_links_the_node_reference():
    assert '(docs/NODES.md)' in _read('README.md')
