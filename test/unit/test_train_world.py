"""rvmtd-train refuses a world it cannot train on before it starts any node."""

import re

import pytest
from rvmtd_ros import train

NO_GOAL = """2D-Map
MinPos: 0 0
MaxPos: 4000 3000
LINES
0 0 4000 0
4000 0 4000 3000
4000 3000 0 3000
0 3000 0 0
"""


@pytest.mark.parametrize('text, message', [
    (NO_GOAL, r"w.map: the map has no goal \(no 'Cairn: Goal' line\); give a task file"),
    (NO_GOAL.replace('LINES', 'Cairn: Goal 9000 1500 0 "" ICON "g"\nLINES'),
     r'w.map: line 4 \(Cairn: Goal\): the goal \(9, 1.5\) is off the map'),
])
def test_a_world_without_a_reachable_goal_is_refused_up_front(tmp_path, capsys, text, message):
    (tmp_path / 'w.map').write_text(text)
    out = tmp_path / 'run'
    assert train.main(['--world', str(tmp_path / 'w.map'), '--episodes', '1',
                       '--out', str(out), '--no-bag']) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith('rvmtd-train: error: --world: ') and len(err.splitlines()) == 1
    assert re.search(message, err), err
    assert not out.exists()  # nothing started, nothing written
