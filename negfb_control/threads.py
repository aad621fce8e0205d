"""One BLAS thread: our linear algebra is many small problems, where threads only cost.

On this 2-core machine, with other processes running, multithreaded OpenBLAS made a
K = 8 GMM fit on 200 samples take 1.07 s instead of 0.09 s (scikit-learn's
``solve_triangular`` calls on tiny matrices contended for the cores). Entry points (the
command line, benchmarks, tests) call ``limit_blas_threads`` once; parallelism comes from
running trials in separate processes instead.
"""

from __future__ import annotations

__all__ = ["limit_blas_threads", "available_cpus"]

_LIMITER = None


def limit_blas_threads(n: int = 1) -> None:
    """Limit BLAS/OpenMP pools to ``n`` threads for the rest of the process."""
    global _LIMITER
    from threadpoolctl import threadpool_limits

    _LIMITER = threadpool_limits(limits=n)


def available_cpus() -> int:
    """The CPUs this process may run on (its affinity where the system has one, else the CPU count)."""
    import os

    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1
