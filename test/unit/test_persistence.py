from pathlib import Path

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


V1_MODELS = ('s1-rvmtd-joint', 'mc-rvmtd-paper', 'mc-rvmtd-lambda-mean', 'mc-gptd')
V1_DIR = Path(__file__).resolve().parents[1] / 'data' / 'v1'


def continue_episode(learner, low, high, steps=12, seed=7):
    """The hand-made cut-off episode make_v1_models.py fed the learners it recorded."""
    rng = np.random.default_rng(seed)
    S = low + (high - low) * rng.random((steps + 1, low.size))
    A = rng.integers(0, learner.n_actions, steps + 1)
    R = -rng.random(steps)
    learner.begin_episode()
    for t in range(steps):
        learner.update(S[t], A[t], R[t], S[t + 1], A[t + 1], False)
    learner.end_episode()


@pytest.mark.parametrize('name', V1_MODELS)
def test_format_1_files_load_to_the_values_they_had(name):
    """Files written by the version-1 code (test/data/make_v1_models.py) give the values
    recorded when they were written, and learn on from where they were."""
    want = np.load(V1_DIR / f'{name}.expected.npz')
    L, extra = load_model(V1_DIR / f'{name}.npz')
    assert extra == {'episode': int(want['episodes']), 'note': name}
    assert L.episodes_ == int(want['episodes'])
    assert L.dictionary_size == int(want['dictionary_size'])
    S, A = want['states'], want['actions']
    # to rounding: the same arithmetic on another CPU's BLAS kernels may differ in the
    # last bits
    def same(got, expected):
        return np.allclose(got, expected, rtol=1e-12, atol=1e-12)

    assert same(L.q_values_batch(S, explore=True), want['q_explore'])
    assert same(L.q_values_batch(S, explore=False), want['q_greedy'])
    mean, std = L.predict(S, A, return_std=True)
    assert same(mean, want['mean']) and same(std, want['std'])
    continue_episode(L, want['low'], want['high'])
    # learning on amplifies those last bits through the RVM's iterations
    assert np.allclose(L.q_values_batch(S, explore=False), want['q_after'], rtol=1e-6,
                       atol=1e-6)


def _rewrite_header(src, dst, change):
    """Copy the model file ``src`` to ``dst`` with ``change(header)`` applied."""
    import json

    with np.load(src) as data:
        arrays = {k: data[k] for k in data.files}
    header = json.loads(arrays['__header__'].tobytes().decode())
    change(header)
    arrays['__header__'] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    np.savez(dst, **arrays)


def test_files_are_written_in_format_2_with_the_configuration_by_field(tmp_path):
    import json

    from rvmtd_core.config import as_dict

    L = _trained('rvmtd-paper', 1)
    save_model(tmp_path / 'm.npz', L)
    with np.load(tmp_path / 'm.npz') as data:
        header = json.loads(data['__header__'].tobytes().decode())
        assert 'scalars' not in data.files and 'paper_y' in data.files
    assert header['version'] == 2 and header['class'] == 'RVMTD'
    config = dict(header['config'])
    config.pop('kernel')
    assert config == as_dict(L.config) and config['targets'] == 'paper'
    M, _ = load_model(tmp_path / 'm.npz')
    assert M.config == L.config and M.method == 'rvmtd-paper'


def test_format_1_options_this_version_lacks_and_unknown_versions_are_refused(tmp_path):
    src = V1_DIR / 'mc-rvmtd-lambda-mean.npz'

    def sarsa(h):
        h['config']['bootstrap'] = 'sarsa'

    _rewrite_header(src, tmp_path / 'sarsa.npz', sarsa)
    with pytest.raises(ValueError, match="sarsa.npz.*bootstrap 'sarsa'"):
        load_model(tmp_path / 'sarsa.npz')

    def future(h):
        h['version'] = 3

    _rewrite_header(src, tmp_path / 'future.npz', future)
    with pytest.raises(ValueError, match='future.npz.*version 3; this version reads 1, 2'):
        load_model(tmp_path / 'future.npz')

    def bad_option(h):
        h['version'] = 2
        h['config'] = {'kernel': h['config']['kernel'], 'nu': -1.0}

    _rewrite_header(src, tmp_path / 'bad.npz', bad_option)
    with pytest.raises(ValueError, match='bad.npz.*nu: must be'):
        load_model(tmp_path / 'bad.npz')


@pytest.mark.parametrize('method', ['rvmtd', 'rvmtd-paper'])
def test_an_unfitted_model_is_saved_and_loaded_unfitted(tmp_path, method):
    preset = PRESETS['mountain-car']
    kernel = StateActionKernel(GaussianKernel(preset.state_variances),
                               preset.action_kernel(MountainCarEnv()))
    L = make_learner(method, kernel, preset.nu, optimistic_value=0.0)
    assert not L.fitted and not hasattr(L, 'rv_weights_')
    save_model(tmp_path / 'm.npz', L)
    M, _ = load_model(tmp_path / 'm.npz')
    assert not M.fitted and M.relevance_vectors == 0
    assert np.array_equal(M.q_values([-0.5, 0.0], explore=False), np.zeros(3))
    run_episode(MountainCarEnv(max_steps=30), M, np.random.default_rng(0), 0.1)
    assert M.fitted and M.episodes_ == 1
