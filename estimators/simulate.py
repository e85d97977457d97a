"""Simulated drives and corner measurements, for tests, tuning and the tracker benchmark.

- :func:`sample_drive`: a trajectory drawn from the motion model itself (its f and its Q), so a
  tracker that assumes that model must be consistent on it.
- :func:`approach_drive`: a recovery-like drive, from ``start_distance`` m out towards the
  hanging frame at the world origin, with random manoeuvres bounded in speed and yaw rate.
- :func:`corner_measurements`: noisy corner pixels with dropped frames, outliers and hidden
  corners.
All randomness comes from the generator passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from estimators.camera import CornerCamera
from estimators.motion import STATE_DIM, CommandLog, MotionModel

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


def _sqrt_psd(Q: FloatArray) -> FloatArray:
    w, V = np.linalg.eigh(0.5 * (Q + Q.T))
    return V * np.sqrt(np.clip(w, 0.0, None))


def sample_drive(model: MotionModel, x0: FloatArray, times: FloatArray,
                 rng: np.random.Generator, commands: CommandLog | None = None) -> FloatArray:
    """States (N, 7) at ``times``: x_{k+1} = f(x_k) + w_k with w_k ~ N(0, Q_k) of the model."""
    states = np.empty((len(times), STATE_DIM))
    states[0] = x0
    for k in range(1, len(times)):
        x, _, Q = model.propagate(states[k - 1], float(times[k - 1]), float(times[k]), commands)
        states[k] = x + _sqrt_psd(Q) @ rng.standard_normal(STATE_DIM)
    return states


def approach_drive(rng: np.random.Generator, duration: float = 20.0, rate_hz: float = 30.0,
                   start_distance: float = 8.0, v_max: float = 0.5, w_max: float = 1.0,
                   substeps: int = 10) -> tuple[FloatArray, FloatArray]:
    """Times (N,) and states (N, 5: x, y, yaw, v, omega) of a drive towards the frame.

    Starts ``start_distance`` m out along world +Y (lateral offset up to +-1 m), facing roughly
    towards the frame, and steers to the frame's centre with a random weaving yaw rate on top
    (|omega| <= w_max, 0 <= v <= v_max), slowing down on the last metre; integrated with
    ``substeps`` Euler steps per frame. Ends at ``duration`` or within 5 cm of the centre.
    """
    dt = 1.0 / rate_hz
    h = dt / substeps
    x, y = rng.uniform(-1.0, 1.0), start_distance
    yaw = math.atan2(x, -y) + rng.uniform(-0.6, 0.6)  # facing -Y (towards the frame) is yaw = pi
    phases = rng.uniform(0, 2 * math.pi, 3)
    freqs = rng.uniform(0.1, 0.5, 3)
    amps = rng.uniform(0.2, 0.6, 3)
    v = w = 0.0
    times, states = [], []
    n = int(duration * rate_hz) + 1
    for k in range(n):
        t = k * dt
        times.append(t)
        states.append((x, y, yaw, v, w))
        dist = math.hypot(x, y)
        if dist < 0.05:
            break
        for _ in range(substeps):
            tt = t
            # forward direction (-sin yaw, cos yaw) pointing at the origin (-x, -y)
            yaw_goal = math.atan2(x, -y)
            err = math.atan2(math.sin(yaw_goal - yaw), math.cos(yaw_goal - yaw))
            weave = sum(a * math.sin(2 * math.pi * f * tt + p)
                        for a, f, p in zip(amps, freqs, phases, strict=True))
            weave *= min(1.0, dist / 1.5)
            w_cmd = float(np.clip(1.5 * err + weave, -w_max, w_max))
            v_cmd = v_max * min(1.0, dist / 1.0) * max(0.2, math.cos(err))
            # first-order response of the vehicle (0.3 s) keeps v and omega smooth
            v += (v_cmd - v) * h / 0.3
            w += (w_cmd - w) * h / 0.3
            x -= v * math.sin(yaw) * h
            y += v * math.cos(yaw) * h
            yaw = math.atan2(math.sin(yaw + w * h), math.cos(yaw + w * h))
            t += h
    return np.asarray(times), np.asarray(states)


@dataclass(frozen=True)
class CornerFrame:
    """One simulated camera frame: time (s), pixels (4, 2), visible (4,), which are outliers."""

    t: float
    pixels: FloatArray
    visible: BoolArray
    outlier: BoolArray


def corner_measurements(camera: CornerCamera, times: FloatArray, states: FloatArray,
                        sigma_px: float, rng: np.random.Generator, drop_rate: float = 0.0,
                        outlier_rate: float = 0.0, outlier_px: tuple[float, float] = (15.0, 60.0),
                        hide_rate: float = 0.0, margin_px: float = 2.0,
                        project=None) -> list[CornerFrame]:
    """Noisy corner pixels per kept frame.

    ``project(x, y, yaw) -> (pixels (4, 2), in_front (4,))`` defaults to the camera's own model.
    A corner is visible when in front and in the image; ``hide_rate`` hides 1-2 random corners of
    a frame (partial detections); ``outlier_rate`` moves a visible corner by a random distance in
    ``outlier_px`` in a random direction; ``drop_rate`` drops whole frames.
    """
    frames = []
    for t, s in zip(times, states, strict=True):
        if rng.random() < drop_rate:
            continue
        if project is None:
            px, _, front = camera.project(float(s[0]), float(s[1]), float(s[2]))
        else:
            px, front = project(float(s[0]), float(s[1]), float(s[2]))
        vis = front & camera.in_image(px, margin_px)
        if rng.random() < hide_rate and vis.sum() >= 3:
            hide = rng.choice(np.flatnonzero(vis), size=int(rng.integers(1, 3)), replace=False)
            vis[hide] = False
        noisy = np.where(vis[:, None], px + sigma_px * rng.standard_normal((4, 2)), np.nan)
        out = vis & (rng.random(4) < outlier_rate)
        for j in np.flatnonzero(out):
            ang = rng.uniform(0, 2 * math.pi)
            noisy[j] += rng.uniform(*outlier_px) * np.array([math.cos(ang), math.sin(ang)])
        if vis.any():
            frames.append(CornerFrame(float(t), noisy, vis, out))
    return frames


def ground_crb(camera: CornerCamera, x: float, y: float, yaw: float, visible: BoolArray,
               sigma_px: float) -> FloatArray | None:
    """Per-frame Cramer-Rao bound sigma^2 (J^T J)^-1 of (x, y, yaw) from the visible corners."""
    _, J, _ = camera.project(x, y, yaw)
    Jv = J[visible].reshape(-1, 3)
    JtJ = Jv.T @ Jv
    if len(Jv) < 3 or np.linalg.cond(JtJ) > 1e12:
        return None
    return np.asarray(sigma_px ** 2 * np.linalg.inv(JtJ), dtype=np.float64)
