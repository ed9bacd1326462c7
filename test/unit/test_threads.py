"""One BLAS thread by default, the user's count when one is set (``rvmtd_core.threads``).

Each case runs in a fresh interpreter: BLAS reads its thread variables when it loads."""

import json
import os
import subprocess
import sys

import pytest
from rvmtd_core.threads import BLAS_THREAD_VARS

BLAS = """
import numpy
from threadpoolctl import threadpool_info
def blas():
    return sorted({p['num_threads'] for p in threadpool_info() if p['user_api'] == 'blas'})
"""
PROBE = BLAS + """
import json, subprocess, sys
before = blas()
{call}
child = subprocess.run([sys.executable, '-c', {child!r}], capture_output=True, text=True)
print(json.dumps({'before': before, 'after': blas(), 'child': json.loads(child.stdout),
                  'result': result}))
""".replace('{child!r}', repr(BLAS + 'import json; print(json.dumps(blas()))'))


def probe(call, **env_vars):
    env = {k: v for k, v in os.environ.items() if k not in BLAS_THREAD_VARS}
    env.update(env_vars)
    out = subprocess.run([sys.executable, '-c', PROBE.replace('{call}', call)], env=env,
                         capture_output=True, text=True, timeout=120, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_limits_this_process_and_its_children_to_one_thread():
    got = probe('from rvmtd_core.threads import limit_blas_threads\n'
                'result = limit_blas_threads()')
    assert got['before'], 'numpy loaded no BLAS that threadpoolctl sees'
    if len(os.sched_getaffinity(0)) > 1:
        assert got['before'][0] > 1  # the default this guards against: one per core
    assert got['result'] == 1
    assert got['after'] == [1]
    assert set(got['child']) == {1}


@pytest.mark.parametrize('var', ['OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS'])
def test_a_count_the_user_set_stands(var):
    got = probe('from rvmtd_core.threads import limit_blas_threads\n'
                'result = limit_blas_threads()', **{var: '2'})
    assert got['result'] is None
    assert got['after'] == [2]
    assert set(got['child']) == {2}


def test_the_experiment_command_limits_before_it_trains(tmp_path):
    got = probe('from rvmtd_core import experiment\n'
                f'experiment.main(["--episodes", "1", "--seeds", "1", "--out", {str(tmp_path)!r},'
                ' "--eval-every", "0", "--no-plots", "--no-progress"])\n'
                'result = None')
    assert got['after'] == [1]
    assert (tmp_path / 'results.csv').exists()
