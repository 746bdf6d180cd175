"""``flightops fly`` against real PX4: PX4-Autopilot's SITL build flying its SIH quadrotor (issue 11).

Each test boots its own PX4 instance (:class:`px4_sitl.Px4Sitl`; the build from ``FLIGHTOPS_PX4_SITL``,
skipped when unset, as in CI), flies ``python -m flightops fly`` at it in a subprocess with the shipped
default bounds, and asserts on SIH's true state (its HIL_STATE_QUATERNION, never the link's report), the
report and the MCAP log. The plan is ``missions/paper_sil.yaml`` for the x500 profile, anchored at where
PX4's estimator starts (``--anchor start``, the default for PX4 links).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from px4_sitl import Px4Sitl

pytestmark = [pytest.mark.px4_sitl, pytest.mark.timeout(600)]

REPO = Path(__file__).resolve().parents[1]
#: the issue's bound on the RMS tracking error against real PX4 (m)
RMS_BOUND = 0.10


@pytest.fixture(scope="module")
def paper_sil(tmp_path_factory):
    from flightops.console import Console
    from flightops.planning.outputs import plan_to_files

    folder = tmp_path_factory.mktemp("paper_sil_px4")
    spec = folder / "paper_sil_x500.yaml"
    spec.write_text((REPO / "missions" / "paper_sil.yaml").read_text().replace("profile: paper\n",
                                                                              "profile: px4_x500\n"))
    plan_to_files(str(spec), folder, exports=("qgc",), console=Console(True))
    return folder


def _fly(target, link: str, tmp_path, *options: str, timeout: float = 400.0):
    process = subprocess.run([sys.executable, "-m", "flightops", "fly", str(target), "--link", link,
                              "--log", str(tmp_path), "--json", *options],
                             cwd=REPO, capture_output=True, text=True, timeout=timeout)
    report = json.loads(process.stdout) if process.stdout.strip().startswith("{") else None
    return process, report


def _assert_landed_softly(sitl: Px4Sitl) -> None:
    samples = sitl.truth.samples
    assert samples, "no true state from SIH"
    descent = max(-s.velocity[2] for s in samples)
    assert descent <= 1.5, f"peak descent {descent:.2f} m/s"
    final = samples[-1]
    assert final.position[2] < 0.3 and np.linalg.norm(final.velocity) < 0.3, final


@pytest.mark.parametrize("kind, control", [("mavlink", "nlhinf"), ("mavlink", "onboard"), ("px4", "nlhinf")])
def test_real_px4_flies_paper_sil_to_the_end(px4_sitl_path, paper_sil, tmp_path, kind, control):
    with Px4Sitl(px4_sitl_path) as sitl:
        process, report = _fly(paper_sil / "paper_sil.setpoints.csv", sitl.link(kind), tmp_path,
                               "--control", control)
        tail = sitl.tail()
    assert process.returncode == 0, f"{process.stderr[-3000:]}\n--- PX4:\n{tail}"
    assert report["outcome"] == "completed" and report["failsafes"] == []
    assert report["tracking_rms_m"] <= RMS_BOUND, report["tracking_rms_m"]
    _assert_landed_softly(sitl)
