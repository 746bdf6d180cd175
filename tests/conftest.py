"""Shared test set-up: keep rerun's and matplotlib's per-user files out of the real home folder; the
real-firmware fixtures (``cf_firmware``, ``px4_sitl``), which skip where no build is pointed at."""

import os
import tempfile

import pytest

_home = tempfile.mkdtemp(prefix="flightops-test-home-")
for key in ("HOME", "XDG_CONFIG_HOME", "XDG_CACHE_HOME", "XDG_DATA_HOME", "MPLCONFIGDIR"):
    os.environ[key] = os.path.join(_home, key.lower()) if key != "HOME" else _home
os.environ.setdefault("RERUN", "on")
os.environ["RERUN_ANALYTICS"] = "off"
os.environ.setdefault("MPLBACKEND", "Agg")


#: The modules whose tests fly in real time (a simulated or real vehicle over real sockets, a ground loop at
#: its rate). They run one at a time on one xdist worker (``--dist loadgroup``), so that two real-time
#: flights never share the machine's cores with each other; the CPU-bound tests run beside them.
REALTIME_MODULES = frozenset({
    "test_cflib_link", "test_crazyflie_firmware_bridge", "test_flightlog_realtime", "test_fly_crazyflie",
    "test_fly_crazyflie_firmware", "test_fly_px4", "test_fly_px4_firmware", "test_fly_px4_sitl",
    "test_px4_firmware_parts", "test_px4_links", "test_px4_sim_parts",
    "test_sim_crazyflie", "test_sim_faults",
})


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.module.__name__ in REALTIME_MODULES:
            item.add_marker(pytest.mark.xdist_group("realtime"))


def _real_firmware(variable: str, what: str) -> str:
    """The path a real-firmware test flies (from ``variable``), or a skip saying how to get one."""
    path = os.environ.get(variable, "").strip()
    if not path:
        pytest.skip(f"{variable} is unset: no {what} to fly (docs/real-firmware.md says how to build one); "
                    "CI has none")
    return path


@pytest.fixture(scope="session")
def cf_firmware_path() -> str:
    """The Crazyflie SITL binary or its folder (``FLIGHTOPS_CF_FIRMWARE``), or the test is skipped."""
    return _real_firmware("FLIGHTOPS_CF_FIRMWARE", "Crazyflie SITL firmware build")


@pytest.fixture(scope="session")
def px4_sitl_path() -> str:
    """The PX4 SITL build folder (``FLIGHTOPS_PX4_SITL``), or the test is skipped."""
    return _real_firmware("FLIGHTOPS_PX4_SITL", "PX4 SITL build")
