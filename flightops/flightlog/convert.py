"""``flightops log convert FLIGHT.ulg -o FLIGHT.mcap``: a PX4 ULog as one of our MCAP flight logs.

The series of :func:`flightops.flightlog.ulog.read_ulog` are written with
:func:`flightops.flightlog.writer.write_flight`, so the result has the Foxglove channels Foxglove
and rerun show without help (``/tf``, ``/vehicle/pose``, ``/events`` as ``foxglove.Log``) beside
ours, every message at its Unix time where the ULog had GNSS time (else PX4's boot clock), and
``flightops review`` and ``read_log`` read it like any flight of ours. The file is written under a
temporary name and renamed, so a failure leaves nothing behind.
"""

from __future__ import annotations

from pathlib import Path

from flightops.errors import InputError
from flightops.flightlog.ulog import read_ulog
from flightops.flightlog.writer import write_flight


def ulog_to_mcap(ulog_path, mcap_path) -> Path:
    """Convert ``ulog_path`` (.ulg) into ``mcap_path`` (.mcap); returns the path written.

    Raises
    ------
    InputError
        The ULog cannot be read (see :func:`read_ulog`), or the output is the input.
    """
    source, target = Path(ulog_path), Path(mcap_path)
    if target.exists() and source.exists() and target.resolve() == source.resolve():
        raise InputError(str(target), "-o", "an output file other than the input", str(target))
    log = read_ulog(source)
    events = log.events.select(log.events.kind != "mode")  # the writer logs a mode change as an event itself
    return write_flight(target, mission=log.mission, vehicle=log.vehicle, controller=log.controller, state=log.state,
                        setpoint=log.setpoint, command=log.command, mode=log.mode, events=events,
                        start_time_ns=log.start_time_ns)
