"""The Crazyflie link's own parts, without a vehicle: its thrust map, its statistics under threads."""

from __future__ import annotations

import math
import threading

import pytest

from flightops.fly.links.cflib_stats import LinkStatistics
from flightops.fly.links.crazyflie_thrust import MAX_COMMAND, MIN_COMMAND, LegacyThrust
from flightops.sim.crazyflie.thrust_map import ThrustMap
from flightops.vehicle.profiles import get_profile


def test_the_links_thrust_map_and_the_imitations_agree_and_follow_the_firmwares_formula():
    """Written apart (the link from the firmware's commander and mixer, the imitation from the same source),
    checked against each other and against power_distribution's a u^2 + b u per motor."""
    profile = get_profile("crazyflie21")
    link, imitation = LegacyThrust.for_profile(profile), ThrustMap()
    a, b = profile.thrust_map.pwm_a, profile.thrust_map.pwm_b
    for newtons in (0.05, 0.2, 0.2845, 0.4, 0.55):
        command = link.command(newtons)
        assert imitation.pwm(newtons) == pytest.approx(command, rel=1e-9)
        u = command / 65535.0
        assert 4 * (a * u * u + b * u) == pytest.approx(newtons, rel=1e-9)  # the firmware's mixer, four motors
        assert link.newtons(command) == pytest.approx(imitation.newtons(command), rel=1e-9)
    assert link.newtons(MIN_COMMAND - 1) == 0.0  # crtp_commander_rpyt.c: below MIN_THRUST is no thrust
    assert link.newtons(65535) == pytest.approx(link.newtons(MAX_COMMAND))  # capped at MAX_THRUST


def test_the_links_thrust_map_refuses_a_vehicle_without_a_pwm_curve():
    with pytest.raises(ValueError, match="PWM"):
        LegacyThrust.for_profile("px4_x500")


def test_statistics_read_while_cflibs_threads_write_never_raise():
    """stats() once iterated deques cflib's threads appended to: "deque mutated during iteration" about
    once in a thousand reads. Every access now holds one lock."""
    statistics = LinkStatistics(period_ms=10)
    stop = threading.Event()
    errors: list[BaseException] = []

    def writer() -> None:
        t, stamp = 0.0, 0
        try:
            while not stop.is_set():
                t += 0.001
                stamp += 10 if stamp % 70 else 30  # now and then two log packets lost
                statistics.state_received(t, stamp & 0xFFFFFF)
                statistics.command_sent(t)
                statistics.echo(t, 0.004)
        except BaseException as exc:  # pragma: no cover - what the test is for
            errors.append(exc)

    threads = [threading.Thread(target=writer) for _ in range(2)]
    for thread in threads:
        thread.start()
    try:
        for _ in range(20000):
            figures = statistics.snapshot(1.0, 0.0)
            assert math.isnan(figures.loss) or 0.0 <= figures.loss <= 1.0
    finally:
        stop.set()
        for thread in threads:
            thread.join()
    assert not errors


def test_statistics_count_the_log_packets_a_timestamp_gap_says_were_lost():
    statistics = LinkStatistics(period_ms=10)
    stamp = 0
    for k in range(100):
        stamp += 30 if k % 10 == 9 else 10  # every tenth packet follows two lost ones
        statistics.state_received(0.5 + k * 0.005, stamp)
    figures = statistics.snapshot(1.0, 0.0)
    assert figures.loss == pytest.approx(20 / (99 + 20), rel=1e-9)  # ten gaps of two; the first packet has none
    assert figures.state_rate_hz == pytest.approx(100.0)


def test_a_connection_still_receiving_gets_more_time_a_stalled_one_does_not():
    from flightops.fly.links.cflib_connection import PATIENCE, STALL_S, _deadline

    assert _deadline(100.0, 10.0, None) == 110.0  # nothing heard: the timeout
    assert _deadline(100.0, 10.0, 103.0) == 110.0  # heard long ago: the timeout
    assert _deadline(100.0, 10.0, 109.8) == pytest.approx(109.8 + STALL_S)  # still arriving: a little more
    assert _deadline(100.0, 10.0, 150.0) == 100.0 + PATIENCE * 10.0  # never more than PATIENCE x the timeout
