"""Margins of the NLH∞ loop broken at the robust term, against independent checks of the closed loop."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import signal
from scipy.interpolate import pade

from flightops.control.margins import loop_at_input, margins
from flightops.control.nlhinf import NLHinfDesign
from flightops.vehicle.profiles import PROFILES

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module", params=["paper", "crazyflie21"])
def designed(request):
    horizontal, _, vertical = NLHinfDesign.for_profile(PROFILES[request.param], 100.0).controllers()
    return request.param, horizontal, vertical


def _stable(a):
    return bool(np.all(np.linalg.eigvals(a).real < 0))


def test_the_broken_loop_closes_into_the_synthesis_closed_loop(designed):
    _, horizontal, vertical = designed
    for c in (horizontal, vertical):
        loop = loop_at_input(c)
        ours = np.sort_complex(np.linalg.eigvals(loop.closed()))
        theirs = np.sort_complex(np.linalg.eigvals(c.closed_loop()[0]))
        assert np.allclose(ours, theirs, atol=1e-6)


def test_gain_margins_are_where_a_gain_at_the_break_destabilises_the_loop(designed):
    # Independent of the frequency response: eigenvalues of the loop closed through a gain k.
    _, horizontal, vertical = designed
    for c in (horizontal, vertical):
        loop = loop_at_input(c)
        m = margins(loop)
        assert m.stable
        up, down = 10 ** (m.gain_margin_up / 20), 10 ** (m.gain_margin_down / 20)
        assert _stable(loop.closed(up * 0.98)) and not _stable(loop.closed(up * 1.02))
        assert _stable(loop.closed(down * 1.02)) and not _stable(loop.closed(down * 0.98))


def _with_delay(loop, delay, order=6):
    """The loop closed through a delay at the break (a Pade approximant of order ``order``)."""
    taylor = [(-delay) ** k / math.factorial(k) for k in range(2 * order + 1)]
    num, den = pade(taylor, order)
    ad, bd, cd, dd = signal.tf2ss(num.coeffs, den.coeffs)
    # u_in = delay(u_out): states [loop; delay], u_out = C x
    a = np.block([[loop.A + loop.B @ (dd * loop.C), loop.B @ cd], [bd @ loop.C, ad]])
    return a


def test_the_delay_margin_is_the_latency_that_destabilises_the_loop(designed):
    _, horizontal, _ = designed
    loop = loop_at_input(horizontal)
    m = margins(loop)
    assert 0.05 < m.delay_margin < 1.0
    assert _stable(_with_delay(loop, 0.9 * m.delay_margin)) and not _stable(_with_delay(loop, 1.1 * m.delay_margin))


def test_the_disk_margin_lies_within_the_classical_ones(designed):
    _, horizontal, vertical = designed
    for c in (horizontal, vertical):
        m = margins(loop_at_input(c))
        assert 0 < m.disk_alpha < 2
        assert m.disk_gain_db[1] <= m.gain_margin_up + 1e-6 and m.disk_gain_db[0] >= m.gain_margin_down - 1e-6
        assert m.disk_phase_deg <= m.phase_margin + 1e-6


def test_the_control_command_reports_and_plots(tmp_path):
    result = subprocess.run([sys.executable, "-m", "flightops", "control", "crazyflie21", "-o", str(tmp_path),
                             "--json"], capture_output=True, text=True, cwd=ROOT)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    axis = report["axes"]["horizontal"]
    assert axis["gamma"] > axis["gamma_opt"] > 0 and axis["margins"]["stable"]
    assert axis["margins"]["phase_margin_deg"] > 20 and axis["poles"]["max_real_part"] < 0
    for path in report["files"].values():
        assert Path(path).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = subprocess.run([sys.executable, "-m", "flightops", "control", "nosuch", "-o", str(tmp_path / "x")],
                         capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 2 and "PROFILE" in bad.stderr and not (tmp_path / "x").exists()
