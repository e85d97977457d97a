"""Guidance onto the hanging frame: crawler kinematics, frame corridor, reference paths, MPC.

Depends on numpy and CasADi only (never on ``recovery`` or ``hil``). Modules:

- :mod:`guidance.kinematics`: track speeds -> body velocity (effective gauge, efficiency), pose
  integration written once for floats / numpy / CasADi; :class:`TrackLimits`.
- :mod:`guidance.frame`: :class:`FrameGeometry`: docked and staging poses, rails, corridor,
  footprint corners, rail violations, docked test.
- :mod:`guidance.path`: :func:`plan_path` -> :class:`ReferencePath` (staging, turn in place,
  straight in; time-parameterised arrays).
- :mod:`guidance.mpc`: :class:`DockingOcp`, the multiple-shooting OCP built once (fatrop default).
- :mod:`guidance.mpc_controller`: :class:`MpcController`; :mod:`guidance.baseline`:
  :class:`GracefulController` (Park & Kuipers); both share :mod:`guidance.controller`
  (:class:`TrackCommand`, :class:`ControllerParams`).
- :mod:`guidance.factory`: :func:`make_controller` from plain numbers.
- :mod:`guidance.sim`: closed-loop simulation on the kinematic model (benchmark, tests).

Conventions: F^W has X starboard, Y forward (away from the carrier), origin at the docked UGV
centre; ``R_world_ugv = rot_z(yaw)``, the UGV's forward axis is ``(-sin yaw, cos yaw)``.
"""
