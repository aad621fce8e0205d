"""Benchmarks and one-off measurement scripts; run each as python -m benchmarks.NAME from the repository root."""
