import os
import stat

import pytest
from rvmtd_core.persistence import atomic_write_bytes


def _mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.mark.parametrize('umask', [0o022, 0o002, 0o077])
def test_new_files_get_the_mode_a_plain_open_gives(tmp_path, umask):
    old = os.umask(umask)
    try:
        with open(tmp_path / 'plain', 'wb') as f:
            f.write(b'x')
        atomic_write_bytes(tmp_path / 'atomic', lambda f: f.write(b'x'))
    finally:
        os.umask(old)
    assert _mode(tmp_path / 'atomic') == _mode(tmp_path / 'plain') == 0o666 & ~umask
    assert (tmp_path / 'atomic').read_bytes() == b'x'
    assert sorted(os.listdir(tmp_path)) == ['atomic', 'plain']  # no temporary left


def test_overwriting_keeps_the_mode_of_the_file_replaced(tmp_path):
    path = tmp_path / 'summary.json'
    path.write_text('{}')
    os.chmod(path, 0o640)
    atomic_write_bytes(path, lambda f: f.write(b'{"a": 1}'))
    assert _mode(path) == 0o640 and path.read_text() == '{"a": 1}'


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / 'model.npz'
    path.write_bytes(b'old')

    def fail(f):
        f.write(b'half')
        raise OSError('disk full')

    with pytest.raises(OSError, match='disk full'):
        atomic_write_bytes(path, fail)
    assert path.read_bytes() == b'old' and os.listdir(tmp_path) == ['model.npz']
