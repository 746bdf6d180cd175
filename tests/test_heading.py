"""Roll and pitch re-expressed at the vehicle's heading (fly/links/heading.py), against scipy's rotations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from flightops.fly.links.heading import MAX_HEADING_RATE, heading_rate, tilt_at_heading


def body_z(roll, pitch, yaw):
    return Rotation.from_euler("ZYX", [yaw, pitch, roll]).apply([0.0, 0.0, 1.0])


def test_the_body_z_axis_stays_where_it_was_commanded():
    rng = np.random.default_rng(7)
    for _ in range(500):
        roll, pitch = rng.uniform(-0.6, 0.6, 2)
        yaw, heading = rng.uniform(-math.pi, math.pi, 2)
        r2, p2 = tilt_at_heading(roll, pitch, yaw, heading)
        assert np.allclose(body_z(r2, p2, heading), body_z(roll, pitch, yaw), atol=1e-12)
    # at the commanded yaw nothing changes; at a quarter turn pitch becomes roll
    assert np.allclose(tilt_at_heading(0.1, 0.2, 0.3, 0.3), (0.1, 0.2), atol=1e-15)
    r, p = tilt_at_heading(0.0, 0.2, 0.0, math.pi / 2)  # +x tilt seen from a body facing +y: its right
    assert r == pytest.approx(0.2) and abs(p) < 1e-12


def test_heading_rate_turns_the_short_way_and_is_bounded():
    assert heading_rate(0.1, 0.0) > 0 and heading_rate(-0.1, 0.0) < 0
    assert heading_rate(math.radians(170), math.radians(-170)) < 0  # 20° the other way round
    assert heading_rate(math.pi - 0.01, 0.0) == MAX_HEADING_RATE
    assert heading_rate(0.2, 0.2) == 0.0
