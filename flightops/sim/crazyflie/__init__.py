"""A simulated Crazyflie 2.1 behind the real CRTP protocol, for stock cflib over ``udp://``.

``SimulatedCrazyflie(physics, port=19850).start()`` serves one vehicle; ``FaultPlan`` (the one of
:mod:`flightops.sim.faults`, re-exported here) says what goes wrong on it; ``serve_crazyflie(args)``
/ ``add_arguments(parser)`` are the command line (``flightops sim crazyflie`` and
``python -m flightops.sim.crazyflie``). One module per CRTP port, as
cflib and the firmware are organised; see :mod:`flightops.sim.crazyflie.server` for how they meet.
"""

from flightops.sim.crazyflie.faults import LinkCounters
from flightops.sim.crazyflie.server import DEFAULT_PORT, PeerSnapshot, SimulatedCrazyflie
from flightops.sim.faults import FaultPlan

__all__ = ["DEFAULT_PORT", "FaultPlan", "LinkCounters", "PeerSnapshot", "SimulatedCrazyflie", "add_arguments",
           "serve_crazyflie"]


def add_arguments(parser):
    """Add the simulated Crazyflie's options to an argparse parser (see :mod:`.cli`)."""
    from flightops.sim.crazyflie.cli import add_arguments as _add

    return _add(parser)


def serve_crazyflie(args, console=None):
    """Serve a simulated Crazyflie until interrupted (see :mod:`.cli`)."""
    from flightops.sim.crazyflie.cli import serve_crazyflie as _serve

    return _serve(args, console)
