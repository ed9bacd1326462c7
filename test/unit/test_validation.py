import numpy as np
import pytest
from rvmtd_core.control import EpsilonSchedule
from rvmtd_core.gptd import GPTD
from rvmtd_core.kernels import GaussianKernel, StateActionKernel, discrete_action_kernel
from rvmtd_core.rvmtd import RVMTD


def _kernel():
    return StateActionKernel(GaussianKernel([0.05, 0.0005]), discrete_action_kernel(3))


@pytest.mark.parametrize('cls', [RVMTD, GPTD])
@pytest.mark.parametrize('kwargs, name', [
    ({'nu': 0.0}, 'nu'), ({'nu': -1.0}, 'nu'), ({'nu': 0.01, 'gamma': 1.5}, 'gamma'),
    ({'nu': 0.01, 'gamma': -0.1}, 'gamma'), ({'nu': 0.01, 'gamma': float('nan')}, 'gamma'),
])
def test_bad_hyper_parameters_name_the_input(cls, kwargs, name):
    with pytest.raises(ValueError, match=name):
        cls(_kernel(), **kwargs)


@pytest.mark.parametrize('kwargs, name', [
    ({'lam': 2.0}, 'lam'), ({'forget': 0.0}, 'forget'), ({'targets': 'x'}, 'targets'),
    ({'refit_every': -1}, 'refit_every'), ({'refit_every': 1.5}, 'refit_every'),
    ({'optimistic_value': float('nan')}, 'optimistic_value'), ({'noise_var': 0.0}, 'noise_var'),
    ({'max_dictionary': 0}, 'max_dictionary'), ({'prior_mean': 'median'}, 'prior_mean'),
    # options this version does not have are refused by name, not ignored
    ({'variant': 'rvmtd'}, 'no option variant'), ({'bootstrap': 'sarsa'}, 'no option bootstrap'),
])
def test_bad_rvmtd_options(kwargs, name):
    with pytest.raises(ValueError, match=name):
        RVMTD(_kernel(), nu=0.01, **kwargs)


def test_a_learner_takes_its_configuration_or_options_by_name():
    from rvmtd_core.gptd import GPTDConfig
    from rvmtd_core.rvmtd import RVMTDConfig

    c = RVMTDConfig(nu=0.01, targets='joint')
    assert RVMTD(_kernel(), c).config is c
    assert RVMTD(_kernel(), c, refit_every=5).config == RVMTDConfig(nu=0.01, targets='joint',
                                                                     refit_every=5)
    assert GPTD(_kernel(), GPTDConfig(sigma=0.5)).config.sigma == 0.5
    with pytest.raises(TypeError, match='RVMTDConfig.*by name'):
        RVMTD(_kernel(), 0.01)  # nu given by position, as older versions took it


def test_bad_gptd_sigma():
    with pytest.raises(ValueError, match='sigma'):
        GPTD(_kernel(), nu=0.01, sigma=0.0)


def test_bad_schedule():
    with pytest.raises(ValueError, match='epsilon start'):
        EpsilonSchedule(start=1.5)


@pytest.mark.parametrize('cls', [RVMTD, GPTD])
@pytest.mark.parametrize('bad', [
    dict(r=float('nan')), dict(r=float('inf')), dict(s=[np.nan, 0.0]), dict(s2=[0.0, np.inf]),
    dict(s=[0.1, 0.2, 0.3]), dict(a=3), dict(a=-1), dict(a2=7),
])
def test_bad_transitions_raise_and_leave_the_model_unchanged(cls, bad):
    L = cls(_kernel(), nu=0.01)
    L.begin_episode()
    L.update([-0.5, 0.0], 1, -1.0, [-0.49, 0.001], 2, False)
    before = {k: v.copy() for k, v in L.get_arrays().items()}
    args = dict(s=[-0.49, 0.001], a=2, r=-1.0, s2=[-0.47, 0.002], a2=1)
    args.update(bad)
    with pytest.raises(ValueError, match='reward|state|action'):
        L.update(args['s'], args['a'], args['r'], args['s2'], args['a2'], False)
    after = L.get_arrays()
    for k in before:
        assert np.array_equal(before[k], after[k], equal_nan=True), k
