"""The world around the library: rendered camera, dataset writer, simulated UGV ECU and plant,
buses, scenarios, sweeps, and the benchmarks that need them (``hil.benchmarks``)."""
