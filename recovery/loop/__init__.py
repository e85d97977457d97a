"""The parts of the per-frame loop that :class:`recovery.system.RecoverySystem` composes.

- :mod:`recovery.loop.clock`: time discipline (control clock, frame stamps, dropped frames);
- :mod:`recovery.loop.calibration_step`: CALIBRATE's gated frames -> calibration + covariance;
- :mod:`recovery.loop.roi`: where the detector searches (mount, predicted track, whole image);
- :mod:`recovery.loop.supervisor_input`: the supervisor's inputs and their named thresholds;
- :mod:`recovery.loop.commands`: the tick's track command and its TRACK_CMD mode.

The components themselves (detector, tracker, controller, supervisor, CAN link) are built from
the configuration in :mod:`recovery.components`.
"""
