import numpy as np
import pytest
from rvmtd_core.control import run_episode
from rvmtd_core.envs import MountainCarEnv
from rvmtd_core.kernels import GaussianKernel, StateActionKernel
from rvmtd_core.persistence import load_model, save_model
from rvmtd_core.presets import PRESETS, make_learner


def _trained(method, episodes=2):
    preset = PRESETS['mountain-car']
    env = MountainCarEnv(max_steps=200)
    kernel = StateActionKernel(GaussianKernel(preset.state_variances), preset.action_kernel(env))
    L = make_learner(method, kernel, preset.nu, optimistic_value=0.0)
    rng = np.random.default_rng(0)
    for _ in range(episodes):
        run_episode(env, L, rng, 0.1)
    return L


@pytest.mark.parametrize('method', ['rvmtd', 'rvmtd-paper', 'gptd'])
def test_save_load_round_trips_exactly(tmp_path, method):
    L = _trained(method)
    path = tmp_path / 'model.npz'
    save_model(path, L, extra={'episode': 2, 'rng': {'state': 5}})
    M, extra = load_model(path)
    assert type(M) is type(L) and M.method == L.method
    assert extra == {'episode': 2, 'rng': {'state': 5}}
    a, b = L.get_arrays(), M.get_arrays()
    assert a.keys() == b.keys()
    for key in a:
        assert np.array_equal(a[key], b[key]), key
    S = np.random.default_rng(1).uniform([-1.2, -0.07], [0.5, 0.07], size=(50, 2))
    assert np.array_equal(L.q_values_batch(S), M.q_values_batch(S))
    assert M.episodes_ == L.episodes_ == 2
    # the loaded learner keeps learning
    run_episode(MountainCarEnv(max_steps=50), M, np.random.default_rng(2), 0.1)
    assert M.episodes_ == 3


def test_truncated_file_is_refused_and_names_the_file(tmp_path):
    path = tmp_path / 'model.npz'
    save_model(path, _trained('gptd', 1))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match='model.npz.*truncated'):
        load_model(path)


def test_foreign_files_are_refused(tmp_path):
    np.savez(tmp_path / 'other.npz', x=np.arange(3))
    with pytest.raises(ValueError, match='no header'):
        load_model(tmp_path / 'other.npz')
    (tmp_path / 'text.npz').write_text('hello')
    with pytest.raises(ValueError, match='not a model'):
        load_model(tmp_path / 'text.npz')
    with pytest.raises(FileNotFoundError, match='missing.npz'):
        load_model(tmp_path / 'missing.npz')


def test_failed_save_leaves_the_previous_model(tmp_path, monkeypatch):
    path = tmp_path / 'model.npz'
    L = _trained('gptd', 1)
    save_model(path, L)
    before = path.read_bytes()

    def boom(*a, **k):
        raise OSError('disk full')

    monkeypatch.setattr(np, 'savez', boom)
    with pytest.raises(OSError):
        save_model(path, L)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ['model.npz']
