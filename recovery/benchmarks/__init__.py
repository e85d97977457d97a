"""Benchmarks behind ``ugv-recovery bench``: each prints a table and returns its figures."""
