"""One BLAS thread: our linear algebra is many small problems, where threads only cost.

On this 2-core machine, with other processes running, multithreaded OpenBLAS made a
K = 8 GMM fit on 200 samples take 1.07 s instead of 0.09 s, and a 3 x 3 triangular solve
(what scikit-learn's ``GaussianMixture`` runs per component and EM step) 10.8 ms instead
of 0.26 ms with both cores busy: a second thread has nothing to share and waits for a busy
core. Entry points (the command line, benchmarks, tests) call ``limit_blas_threads`` once;
parallelism comes from running trials in separate processes instead.

A BLAS library reads its thread count when it loads, and most load later than the entry
point (scipy's OpenBLAS, which scikit-learn's solves use, with ``scipy.linalg``; CasADi's
with its solvers): so the limit is both applied to the libraries already loaded
(``threadpoolctl``) and set in the environment (:data:`BLAS_THREAD_VARIABLES`) for those
loaded afterwards, and for the processes this one starts. Until 0.9.0 only the first was
done, at a point where no BLAS was loaded yet: the command line's runs kept two threads.
A thread count the user exported in one of those variables is left as it is.
"""

from __future__ import annotations

import os

__all__ = ["limit_blas_threads", "available_cpus", "BLAS_THREAD_VARIABLES"]

#: The variables OpenBLAS, OpenMP, MKL, BLIS and Accelerate read for their thread count
BLAS_THREAD_VARIABLES: tuple[str, ...] = (
    "OPENBLAS_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "BLIS_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
)

_LIMITER = None


def limit_blas_threads(n: int = 1) -> None:
    """Limit BLAS/OpenMP pools to ``n`` threads for the rest of the process and its children.

    Nothing changes when the user has set one of :data:`BLAS_THREAD_VARIABLES`.
    """
    global _LIMITER
    if any(os.environ.get(name) for name in BLAS_THREAD_VARIABLES):
        return
    for name in BLAS_THREAD_VARIABLES:
        os.environ[name] = str(n)
    from threadpoolctl import threadpool_limits

    _LIMITER = threadpool_limits(limits=n)


def available_cpus() -> int:
    """The CPUs this process may run on (its affinity where the system has one, else the CPU count)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1
