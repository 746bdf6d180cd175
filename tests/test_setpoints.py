"""The setpoint file: round trip, determinism, and one message per kind of bad file."""

import numpy as np
import pytest

from flightops.errors import InputError
from flightops.setpoints import SetpointMeta, SetpointTable, format_setpoints, parse_setpoints, read_setpoints


def _table(n=50, rate=50.0, speed=1.0):
    t = np.arange(n) / rate
    pos = np.column_stack([speed * t, 0.5 * t, 1.0 + 0 * t])
    vel = np.tile([speed, 0.5, 0.0], (n, 1))
    acc = np.zeros((n, 3))
    meta = SetpointMeta(mission="m", vehicle="paper", rate_hz=rate, workspace_center=(0, 0, 1),
                        workspace_half_extents=(5, 5, 1), max_speed=2.0, max_acceleration=2.0,
                        extra={"plan_hash": "abc"})
    return SetpointTable(t, pos, vel, acc, np.zeros(n), np.full(n, -1), meta)


def test_round_trip(tmp_path):
    table = _table()
    path = tmp_path / "s.csv"
    path.write_text(format_setpoints(table))
    back = read_setpoints(path)
    assert np.allclose(back.position, table.position, atol=1e-6)
    assert np.allclose(back.velocity, table.velocity, atol=1e-6)
    assert back.meta.extra["plan_hash"] == "abc"
    assert back.meta.rate_hz == 50 and back.meta.max_speed == 2
    assert format_setpoints(back) == format_setpoints(table)


def test_interpolation_and_hold():
    table = _table()
    sp = table.at(0.51)
    assert sp.position[0] == pytest.approx(0.51, abs=1e-9)
    end = table.at(100.0)
    assert np.allclose(end.position, table.position[-1]) and not end.velocity.any()


def _bad(text):
    with pytest.raises(InputError) as info:
        parse_setpoints(text, "s.csv")
    return info.value


def test_wrong_format_line():
    assert _bad("# format: other/1\n").field == "line 1"


def test_bad_row_names_its_line():
    lines = format_setpoints(_table()).splitlines()
    header = next(i for i, l in enumerate(lines) if l.startswith("t,"))
    lines[header + 3] = lines[header + 3].replace("0.000000", "nan", 1)
    err = _bad("\n".join(lines))
    assert err.field == f"line {header + 4}"


def test_non_constant_step():
    lines = format_setpoints(_table()).splitlines()
    header = next(i for i, l in enumerate(lines) if l.startswith("t,"))
    parts = lines[header + 5].split(",")
    parts[0] = "0.095000"
    lines[header + 5] = ",".join(parts)
    assert "constant time step" in _bad("\n".join(lines)).expected


def test_outside_workspace_and_over_speed():
    assert "workspace" in _bad(format_setpoints(_table(n=400, speed=1.0))).expected  # x reaches ~8 m
    table = _table(speed=3.0)
    assert "speed" in _bad(format_setpoints(table)).expected


def test_missing_metadata():
    text = format_setpoints(_table()).replace("# vehicle: paper\n", "")
    assert "vehicle" in _bad(text).expected


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_setpoints(tmp_path / "none.csv")


def test_atomic_write_leaves_usual_permissions(tmp_path):
    import os
    import stat

    from flightops.atomic import write_atomic

    path = write_atomic(tmp_path / "f.txt", "x")
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~mask
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_the_mission_tilt_limit_travels_in_the_header_and_sets_the_ground_loop_ceiling(tmp_path):
    from dataclasses import replace

    from flightops.fly.session import _outer_loop
    from flightops.vehicle.profiles import PROFILES

    table = _table()
    table = SetpointTable(table.t, table.position, table.velocity, table.acceleration, table.yaw, table.target,
                          replace(table.meta, max_tilt_deg=20.0))
    text = format_setpoints(table)
    assert "# max_tilt_deg: 20\n" in text
    back = parse_setpoints(text, "s.csv")
    assert back.meta.max_tilt_deg == 20.0 and "max_tilt_deg" not in back.meta.extra
    loop = _outer_loop("nlhinf", PROFILES["paper"], 100.0, back)
    assert loop.batch.mission_tilt == pytest.approx(np.radians(20.0))  # the release's ceiling
    untilted = SetpointTable(*(getattr(back, k) for k in ("t", "position", "velocity", "acceleration", "yaw", "target")),
                             replace(back.meta, max_tilt_deg=None))
    assert _outer_loop("nlhinf", PROFILES["paper"], 100.0, untilted).batch.mission_tilt == pytest.approx(np.radians(25.0))
    with pytest.raises(InputError, match="max_tilt_deg") as info:
        parse_setpoints(text.replace("max_tilt_deg: 20", "max_tilt_deg: 120"), "s.csv")
    assert info.value.field.startswith("line ")
