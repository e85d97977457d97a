"""The world around the library: rendered camera, simulated UGV ECU, buses, scenarios,
recordings."""
