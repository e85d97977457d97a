"""Consistency metrics: NEES, NIS, and the chi-square acceptance interval of their averages.

A filter is consistent when its errors match its covariance: the normalised estimation error
squared, NEES = e^T P^-1 e, of an n-dimensional state is chi-square with n degrees of freedom, so
the average over M Monte-Carlo runs, times M, is chi-square with M n degrees of freedom
(Bar-Shalom, Li, Kirubarajan 2001, ch. 5.4). NIS is the same for innovations.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

FloatArray = NDArray[np.float64]


def state_error(x_true: ArrayLike, x_est: ArrayLike, angle_index: int | None = 2) -> FloatArray:
    """x_est - x_true with the angle component wrapped to (-pi, pi]."""
    e = np.asarray(x_est, dtype=float) - np.asarray(x_true, dtype=float)
    if angle_index is not None:
        e[..., angle_index] = -np.remainder(-e[..., angle_index] + np.pi, 2 * np.pi) + np.pi
    return e


def nees(error: ArrayLike, cov: ArrayLike) -> float:
    """Normalised estimation error squared e^T P^-1 e."""
    e = np.asarray(error, dtype=float)
    P = np.asarray(cov, dtype=float)
    if P.shape != (len(e), len(e)):
        raise ValueError(f"nees: covariance shape {P.shape} does not match error {e.shape}")
    return float(e @ np.linalg.solve(P, e))


def nis(innovation: ArrayLike, innovation_cov: ArrayLike) -> float:
    """Normalised innovation squared y^T S^-1 y."""
    return nees(innovation, innovation_cov)


def chi2_interval(dof: int, runs: int = 1, probability: float = 0.95) -> tuple[float, float]:
    """Two-sided interval of the average of ``runs`` independent chi-square(dof) values."""
    if dof < 1 or runs < 1 or not 0 < probability < 1:
        raise ValueError(f"chi2_interval: need dof >= 1, runs >= 1, 0 < p < 1; got "
                         f"{dof}, {runs}, {probability}")
    a = (1.0 - probability) / 2.0
    n = dof * runs
    return float(chi2.ppf(a, n) / runs), float(chi2.ppf(1.0 - a, n) / runs)
