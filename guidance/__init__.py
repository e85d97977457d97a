"""Guidance onto the hanging frame: crawler kinematics, frame corridor, reference paths, MPC."""
