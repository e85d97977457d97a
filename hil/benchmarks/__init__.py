"""Benchmarks behind ``ugv-recovery bench`` that need the simulated world (ECU, renderer,
scenario); the others are in :mod:`recovery.benchmarks`."""
