"""One BLAS thread: the model's matrices are tiny (at most 26 x 26), so threaded BLAS only adds overhead, and
campaigns get their parallelism from processes (bench/README.md)."""

import contextlib

from threadpoolctl import ThreadpoolController, threadpool_limits

_CONTROLLER: ThreadpoolController | None = None


def single_threaded_blas():
    """Limit BLAS (OpenBLAS, MKL) to one thread in this process; keep the returned object alive."""
    return threadpool_limits(limits=1, user_api="blas")


@contextlib.contextmanager
def one_blas_thread():
    """BLAS limited to one thread inside the block, the caller's limit restored after it: entered by the library's
    own hot functions (:func:`vbi.coupling.solve_events`), so a notebook or script calling them gets the CLI's
    speed. The BLAS libraries are looked up once per process (a ThreadpoolController), not on every call."""
    global _CONTROLLER
    if _CONTROLLER is None:
        _CONTROLLER = ThreadpoolController()
    with _CONTROLLER.limit(limits=1, user_api="blas"):
        yield
