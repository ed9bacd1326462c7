"""rvmtd_core: sparse Bayesian value-function approximation (RVMTD) and its GPTD baseline.

ROS-free: numpy, scipy and Gymnasium only.
"""

from rvmtd_core.control import EpsilonSchedule, run_episode
from rvmtd_core.gptd import GPTD, GPTDConfig
from rvmtd_core.kernels import (
    GaussianKernel,
    StateActionKernel,
    TableActionKernel,
    compass_action_kernel,
    discrete_action_kernel,
    gaussian_action_kernel,
)
from rvmtd_core.persistence import load_model, save_model
from rvmtd_core.rvmtd import RVMTD, RVMTDConfig
from rvmtd_core.sparse_bayes import FastRVM

__all__ = [
    'EpsilonSchedule', 'FastRVM', 'GPTD', 'GPTDConfig', 'GaussianKernel', 'RVMTD',
    'RVMTDConfig', 'StateActionKernel',
    'TableActionKernel', 'compass_action_kernel', 'discrete_action_kernel',
    'gaussian_action_kernel', 'load_model', 'run_episode', 'save_model',
]
