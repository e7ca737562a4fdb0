"""One BLAS thread per process: the model's matrices are tiny (at most 26 x 26), so threaded BLAS only adds
overhead, and campaigns get their parallelism from processes (bench/README.md)."""

from threadpoolctl import threadpool_limits


def single_threaded_blas():
    """Limit BLAS (OpenBLAS, MKL) to one thread in this process; keep the returned object alive."""
    return threadpool_limits(limits=1, user_api="blas")
