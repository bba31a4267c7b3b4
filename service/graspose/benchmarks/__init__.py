"""Benchmarks that print figures and write them to files (never timed tests)."""
