"""Benchmarks and one-off measurement scripts, run from the repository root as
``python -m benchmarks.<name>`` (``docs/benchmarks.md``); not part of the installed packages."""

from negfb_control.threads import limit_blas_threads, set_plan_processes

# as the command line does, before any benchmark loads a BLAS: the figures are the runs'
limit_blas_threads()
# a plan's starts in the benchmark's own process, so that its CPU times and phases are the
# plan's and compare with the earlier records; bench_starts measures forked starts apart
set_plan_processes(1)
