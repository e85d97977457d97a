"""The one angle wrap of estimators/ and recovery/."""

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from estimators.angles import wrap_angle


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_wrap_lands_in_the_half_open_interval_and_keeps_the_angle(a):
    w = wrap_angle(a)
    assert isinstance(w, float) and -math.pi < w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)


def test_scalar_and_array_paths_agree_and_keep_shapes():
    a = np.array([[-3 * math.pi, -math.pi, 0.0], [math.pi, 2.5 * math.pi, 7.0]])
    w = wrap_angle(a)
    assert w.shape == a.shape
    assert np.allclose(w, [[wrap_angle(float(v)) for v in row] for row in a], atol=0, rtol=0)
    assert wrap_angle(-math.pi) == math.pi and wrap_angle(np.float64(0.5)) == 0.5
    assert isinstance(wrap_angle(np.float64(0.5)), float)
