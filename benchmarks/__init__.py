"""Solver and closed-loop benchmarks, run on demand (``python -m benchmarks.<name>``)."""
