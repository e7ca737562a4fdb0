"""One BLAS thread per process: the model's matrices are tiny (at most 26 x 26), so threaded BLAS only adds
overhead, and campaigns get their parallelism from processes (measured here: the 20 x 29 campaign takes 7.5 s
with one BLAS thread per worker against 23 s with the default pool)."""

from threadpoolctl import threadpool_limits


def single_threaded_blas():
    """Limit BLAS (OpenBLAS, MKL) to one thread in this process; keep the returned object alive."""
    return threadpool_limits(limits=1, user_api="blas")
