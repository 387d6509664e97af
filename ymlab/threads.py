"""How many threads BLAS may use inside ymlab's small dense and sparse solves; child processes that die with
their parent (:func:`die_with_parent`).

The FEM's matrices are small (a few hundred to a few thousand unknowns after condensation), so OpenBLAS's
threads cost more in start-up and contention than they save: with another busy process on a 2-core machine a
squeeze ran 5–20 × slower on OpenBLAS's default threads than on one (``benchmarks/fem_squeeze.py`` measures
both). ymlab therefore runs the FEM, the grasp sampler and the ν interpolation on ``YMLAB_BLAS_THREADS``
threads, 1 unless that variable says otherwise (``0`` or ``default``: leave BLAS as it is). Torch keeps its own
thread setting for training and evaluation.
"""
from __future__ import annotations

import contextlib
import functools
import os

ENV = "YMLAB_BLAS_THREADS"


def blas_thread_count(threads: int | None = None) -> int | None:
    """The BLAS thread limit to apply: ``threads`` if given, else ``$YMLAB_BLAS_THREADS``, else 1; None: no limit."""
    if threads is None:
        raw = os.environ.get(ENV, "1").strip().lower()
        if raw in ("0", "default", ""):
            return None
        try:
            threads = int(raw)
        except ValueError:
            raise ValueError(f"{ENV} must be a positive integer, 0 or 'default', got {raw!r}") from None
    if threads == 0:
        return None
    if threads < 0:
        raise ValueError(f"BLAS threads must be positive (0: no limit), got {threads}")
    return int(threads)


@contextlib.contextmanager
def blas_threads(threads: int | None = None):
    """Limit BLAS to :func:`blas_thread_count` threads inside the block (threadpoolctl); restored after."""
    n = blas_thread_count(threads)
    if n is None:
        yield
        return
    with _controller().limit(limits=n, user_api="blas"):
        yield


@functools.lru_cache(maxsize=1)
def _controller():
    """One threadpoolctl controller (inspecting the loaded libraries costs ms), made once numpy and scipy's
    BLAS are loaded."""
    import scipy.linalg  # noqa: F401  (loads scipy's BLAS before the inspection)
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def limited_blas(func):
    """Run ``func`` under :func:`blas_threads` (the default count; see the module docstring)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with blas_threads():
            return func(*args, **kwargs)

    return wrapper


def die_with_parent(parent_pid: int) -> None:
    """In a child process (a dataset worker, the fTetWild child): be killed when the process that started it
    dies (Linux ``PR_SET_PDEATHSIG``), so a killed run leaves nothing behind; elsewhere, a thread that watches
    the parent."""
    import signal

    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)  # the C library this process runs on (glibc or musl)
        if libc.prctl(1, signal.SIGKILL) != 0:  # PR_SET_PDEATHSIG
            raise OSError(ctypes.get_errno(), "prctl")
    except (OSError, AttributeError):
        import threading
        import time

        def watching():
            while True:
                time.sleep(1.0)
                if os.getppid() != parent_pid:
                    os._exit(1)

        threading.Thread(target=watching, daemon=True).start()
    if os.getppid() != parent_pid:  # the parent died before the request took effect
        os._exit(1)
