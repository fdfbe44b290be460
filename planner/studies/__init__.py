"""Benchmarks and results regeneration; only the command line and the tests import this."""
