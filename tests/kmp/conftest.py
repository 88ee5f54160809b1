"""tests/kmp: one BLAS thread per test, as ``make test`` exports (OPENBLAS_NUM_THREADS=1).

The KMP tests are many small dense factorisations; on the shared 2-core machine a
multi-threaded BLAS that spins while other jobs hold the cores made a 150 x 150 Cholesky
take 80 ms instead of 0.1 ms, which turned these tests from seconds into minutes when run
without the Makefile's environment.
"""
import pytest
from threadpoolctl import threadpool_limits


@pytest.fixture(autouse=True)
def _one_blas_thread():
    with threadpool_limits(limits=1, user_api="blas"):
        yield
