"""The README's parameter tables are the nodes' own declarations."""

import os

from sim_bridge.params import node_tables

README = os.path.join(os.path.dirname(__file__), '..', '..', 'README.md')


def test_the_readme_shows_every_node_parameter_with_its_default():
    with open(README) as f:
        text = f.read()
    for node, table in node_tables().items():
        assert table in text, f'README.md: the {node} parameter table is out of date; ' \
                              f'paste it from `python -m sim_bridge.params`'
