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

One plan's optimiser starts may share :func:`plan_processes` processes
(``planners.forked``): this process's CPUs, or :data:`PLAN_PROCESSES_VARIABLE` where it is
set; a process running one of several parallel trials is given 1 (:func:`set_plan_processes`),
as its trials already share the CPUs.
"""

from __future__ import annotations

import os

__all__ = [
    "limit_blas_threads",
    "available_cpus",
    "plan_processes",
    "set_plan_processes",
    "BLAS_THREAD_VARIABLES",
    "PLAN_PROCESSES_VARIABLE",
]

#: The variables OpenBLAS, OpenMP, MKL, BLIS and Accelerate read for their thread count
BLAS_THREAD_VARIABLES: tuple[str, ...] = (
    "OPENBLAS_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "BLIS_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
)

#: The environment variable that sets :func:`plan_processes` (1: every start in this process)
PLAN_PROCESSES_VARIABLE = "NEGFB_PLAN_PROCESSES"

_LIMITER = None
_plan_processes: int | None = None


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


def plan_processes() -> int:
    """The processes one plan's starts may share: :func:`set_plan_processes`'s, else the environment's, else the CPUs.

    Raises ``InputError`` naming :data:`PLAN_PROCESSES_VARIABLE` if it is set to anything but
    a whole number of at least 1.
    """
    if _plan_processes is not None:
        return _plan_processes
    raw = os.environ.get(PLAN_PROCESSES_VARIABLE, "").strip()
    if not raw:
        return available_cpus()
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        from negfb_control.errors import InputError

        raise InputError(
            PLAN_PROCESSES_VARIABLE,
            None,
            f"must be a whole number, at least 1 (1: no forked processes); got {raw!r}",
        )
    return n


def set_plan_processes(n: int | None) -> None:
    """Set :func:`plan_processes` for this process (``None``: the environment's or the CPUs again)."""
    global _plan_processes
    if n is not None and (not isinstance(n, int) or n < 1):
        raise ValueError(f"plan processes must be a whole number, at least 1; got {n!r}")
    _plan_processes = n
