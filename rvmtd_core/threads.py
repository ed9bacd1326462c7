"""How many threads numpy's BLAS may use: one, unless the user chose otherwise.

The learners' matrices have hundreds of rows, and at that size OpenBLAS's default of one
thread per core spends more time handing work between threads than doing it. Headless RVMTD
on S2 ran 9 times slower with it on 2 cores. In lockstep the simulator and the learner
also share the cores. The command-line tools and the nodes call :func:`limit_blas_threads`
on start; scripts of your own can call it too.
"""

from __future__ import annotations

import os

from threadpoolctl import threadpool_limits

#: Environment variables that choose a BLAS thread count; any one set means the user's count.
BLAS_THREAD_VARS = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')


def limit_blas_threads(n=1):
    """Limit numpy's BLAS to ``n`` threads in this process and in the processes it starts,
    unless one of :data:`BLAS_THREAD_VARS` is set: then the user's choice stands.

    :return: ``n``, or ``None`` when the user's choice stands.
    """
    if any(os.environ.get(v) for v in BLAS_THREAD_VARS):
        return None
    for v in BLAS_THREAD_VARS:
        os.environ[v] = str(n)  # for child processes, which read it when BLAS loads
    threadpool_limits(n, user_api='blas')
    return n
