"""Benchmarks and one-off measurement scripts, run from the repository root as
``python -m benchmarks.<name>`` (``docs/benchmarks.md``); not part of the installed packages."""

from negfb_control.threads import limit_blas_threads

# as the command line does, before any benchmark loads a BLAS: the figures are the runs'
limit_blas_threads()
