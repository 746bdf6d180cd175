"""The one angle wrap: its range, and the same bits from floats, numpy arrays and numba."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightops.angles import wrap_angle
from flightops.vehicle import fast_step


@pytest.fixture(scope="module")
def angles():
    rng = np.random.default_rng(7)
    edges = np.array([0.0, math.pi, -math.pi, 2 * math.pi, -2 * math.pi, 3 * math.pi, 1e-12, -1e-12])
    return np.concatenate([rng.uniform(-50.0, 50.0, 2000), edges])


def test_wraps_into_minus_pi_to_pi_and_keeps_the_direction(angles):
    wrapped = wrap_angle(angles)
    assert np.all(wrapped >= -math.pi) and np.all(wrapped < math.pi)
    # the same direction: IEEE remainder (exact, range [-pi, pi]) agrees but for the rounding of the shift by pi
    reference = np.array([math.remainder(a, math.tau) for a in angles])
    assert np.allclose(np.cos(wrapped), np.cos(reference), atol=1e-12)
    assert np.allclose(np.sin(wrapped), np.sin(reference), atol=1e-12)
    assert wrap_angle(math.pi) == -math.pi and wrap_angle(0.25) == pytest.approx(0.25, abs=1e-15)


def test_floats_arrays_and_the_compiled_step_give_the_same_bits(angles):
    as_array = wrap_angle(angles)
    as_floats = np.array([wrap_angle(float(a)) for a in angles])
    np.testing.assert_array_equal(as_array, as_floats)
    if fast_step.AVAILABLE:
        compiled = np.array([fast_step._wrap(float(a)) for a in angles])
        np.testing.assert_array_equal(as_array, compiled)
