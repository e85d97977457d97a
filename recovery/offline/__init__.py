"""Tools a real carrier uses away from the control loop: recording a run (MCAP with Foxglove
schemas), replaying and tuning the trackers on recordings, CAN logs, and keypoint evaluation and
drawings.

Nothing here imports the simulator (``hil``): a carrier records and replays with the library
alone. The run-time system (``recovery`` outside ``cli/``, ``offline/``, ``benchmarks/`` and
``kpnet/``) never imports this package; the simulator (``hil``) and the CLI may.

- :mod:`recovery.offline.recording` — the MCAP recording writer and reader.
- :mod:`recovery.offline.foxglove` — Foxglove schemas and message builders for the recordings.
- :mod:`recovery.offline.replay` — re-run the trackers (and the detector) on a recording.
- :mod:`recovery.offline.tuning` — tune the tracker noise on recordings (Optuna).
- :mod:`recovery.offline.canlog` — record CAN traffic and play a log back at recorded timing.
- :mod:`recovery.offline.overlay` — drawings of detections and poses on images.
- :mod:`recovery.offline.keypoint_eval` — the paper's keypoint metrics on COCO sets.
"""
