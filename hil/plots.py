"""Top-down plot of a closed-loop run: frame, rails, corridor, reference path, true and estimated
paths with covariance ellipses (world frame F^W, metres)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hil.scenario import ScenarioResult


def plot_top_down(result: ScenarioResult, frame_geometry, path: str | Path,
                  ellipse_every: int = 10) -> None:
    """Write the top-down plot of ``result`` to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Ellipse, Rectangle

    g = frame_geometry
    fig, ax = plt.subplots(figsize=(7, 8), dpi=110)
    ax.add_patch(Rectangle((-g.frame_width / 2, -g.frame_length / 2), g.frame_width,
                           g.frame_length, facecolor="0.85", edgecolor="0.3", label="frame"))
    ys = np.linspace(-g.frame_length / 2, g.mouth_y, 50)
    hw = g.half_width(ys)
    ax.plot(hw, ys, color="tab:red", lw=1, label="corridor")
    ax.plot(-hw, ys, color="tab:red", lw=1)
    for x in (-g.rail_x, g.rail_x):
        ax.plot([x, x], [-g.frame_length / 2, g.frame_length / 2], color="k", lw=2)
    if result.reference_path is not None:
        ax.plot(result.reference_path[:, 0], result.reference_path[:, 1], "--", color="tab:green",
                lw=1.2, label="reference path")
    moving = [f for f in result.frames if f.state not in ("CALIBRATE", "WAIT")]
    true_xy = np.array([f.true_pose[:2] for f in moving]) if moving else np.zeros((0, 2))
    est = [f for f in moving if f.estimate is not None]
    if len(true_xy):
        ax.plot(true_xy[:, 0], true_xy[:, 1], color="tab:blue", lw=1.5, label="true path")
    if est:
        exy = np.array([f.estimate[:2] for f in est])
        ax.plot(exy[:, 0], exy[:, 1], color="tab:orange", lw=1, label="estimated path")
        for f in est[::ellipse_every]:
            cov = np.asarray(f.cov_xy)
            vals, vecs = np.linalg.eigh(cov)
            angle = np.degrees(np.arctan2(vecs[1, 1], vecs[0, 1]))
            w, h = 2 * 2.0 * np.sqrt(np.maximum(vals[::-1], 0))  # 2-sigma
            ax.add_patch(Ellipse(f.estimate[:2], w, h, angle=angle, fill=False,
                                 color="tab:orange", lw=0.7))
    s = result.summary()
    ax.set_title(f"seed {s['seed']}: {'docked' if s['docked'] else s['reason']}, lateral "
                 f"{s['lateral_err_cm']:.1f} cm, yaw {s['yaw_err_deg']:.2f} deg, "
                 f"{s['time_s']:.1f} s\n(ellipses: 2-sigma position, every {ellipse_every} frames)",
                 fontsize=9)
    ax.set_xlabel("x (m, starboard)")
    ax.set_ylabel("y (m, away from the carrier)")
    ax.set_aspect("equal", adjustable="box")
    xs = [-1.2, 1.2] + ([] if not len(true_xy) else [true_xy[:, 0].min(), true_xy[:, 0].max()])
    ax.set_xlim(min(xs) - 0.2, max(xs) + 0.2)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
