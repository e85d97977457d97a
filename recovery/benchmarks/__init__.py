"""Benchmarks behind ``ugv-recovery bench`` on the library alone: each prints a table and returns
its figures. The ones that need the simulated world are in ``hil.benchmarks``."""
