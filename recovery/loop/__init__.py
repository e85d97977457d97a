"""The parts of the per-frame loop that :class:`recovery.system.RecoverySystem` composes.

- :mod:`recovery.loop.clock`: time discipline (control clock, frame stamps, dropped frames);
- :mod:`recovery.loop.roi`: where the detector searches (mount, predicted track, whole image);
- :mod:`recovery.loop.intake`: a frame's stamp check, then CALIBRATE or the tracker, and the
  detection streak the supervisor sees;
- :mod:`recovery.loop.calibration_step`: CALIBRATE's gated frames -> calibration + covariance;
- :mod:`recovery.loop.corners`: the tracker's corner update and its measurement strings;
- :mod:`recovery.loop.supervisor_input`: the supervisor's inputs and their named thresholds;
- :mod:`recovery.loop.commands`: the tick's decision, the track command and its TRACK_CMD mode;
- :mod:`recovery.loop.result`: :class:`StepResult`, what one step decided.

The components themselves (detector, tracker, controller, supervisor, CAN link) and these
parts are built from the configuration in :mod:`recovery.components`.
"""
