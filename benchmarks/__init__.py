"""Benchmarks and one-off measurement scripts, run from the repository root as
``python -m benchmarks.<name>`` (``docs/benchmarks.md``); not part of the installed packages."""
