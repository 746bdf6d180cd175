"""The protobuf messages of a flight log, and the MCAP schema records that describe them.

Standard channels use the Foxglove schemas (``foxglove.FrameTransform``, ``foxglove.PoseInFrame``,
``foxglove.PosesInFrame``, ``foxglove.Log``, ``foxglove.SceneUpdate``), so Foxglove and rerun show
them without help. What has no Foxglove schema is defined in the proto3 package ``flightops``
(``flightops/flightlog/proto/flightops/flightlog.proto``; its generated module
``flightlog_pb2.py`` is made by ``tools/gen_flightlog_proto.py``, so using it needs no protoc):

``flightops.VehicleState``
    vehicle_time (s), position (m, world ENU), velocity (m/s, ENU), attitude (unit quaternion,
    body FLU -> world ENU), body_rates (rad/s, FLU), battery_voltage (V), collective_thrust
    (N, optional: measured or estimated; absent when the vehicle does not report it),
    vehicle_stamp (s, optional: the vehicle's own timestamp of the state, on its clock: PX4's
    time_boot_ms, the Crazyflie's log block timestamp; absent when the link has none).
``flightops.Setpoint``
    one row of the setpoint file: vehicle_time (the row's t, s), position (m), velocity (m/s),
    acceleration (m/s^2), yaw (rad), target (index of the target held, -1 while travelling).
``flightops.OuterLoopCommand``
    vehicle_time (s), thrust (collective, N), roll, pitch, yaw (rad), yaw_rate (rad/s), error (9:
    the controller's e = [xi - xi_d, xi_dot - xi_dot_d, integral of (xi - xi_d)], eq. 25-29) and
    estimate (9: its estimator's state).
``flightops.LinkStatistics``
    vehicle_time (s), rate_hz (state messages received per second), latency_s (s), loss (fraction
    of messages lost, 0..1), clock_offset_s (s, optional: the ground's flight clock, vehicle_time,
    minus the vehicle's clock: the smallest receive time minus vehicle_stamp over the last 10 s,
    which is the offset plus the fastest delivery).
``flightops.FlightMode``
    vehicle_time (s), mode (the flight state machine's state name).

vehicle_time is the flight's time in seconds on the ground's clock (0 when the executor started;
for a state, when the ground received it); the MCAP log_time of every message is the same instant
as Unix time in nanoseconds. The vehicle's own clock is in VehicleState.vehicle_stamp. Vectors use ``foxglove.Vector3`` and
``foxglove.Quaternion`` so that Foxglove's plot panel can address ``position.x``.

The MCAP schema of a channel is the ``FileDescriptorSet`` of its message (the file and every file
it depends on), which is what Foxglove and rerun decode protobuf channels with.
"""

from __future__ import annotations

from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap_protobuf.schema import build_file_descriptor_set

from flightops.flightlog.flightlog_pb2 import FlightMode, LinkStatistics, OuterLoopCommand, Setpoint, VehicleState

PROTO_FILE = "flightops/flightlog.proto"
PACKAGE = "flightops"

#: Every message class a flight log uses, by its full protobuf name.
MESSAGE_CLASSES = {cls.DESCRIPTOR.full_name: cls for cls in (
    VehicleState, Setpoint, OuterLoopCommand, LinkStatistics, FlightMode,
    FrameTransform, PoseInFrame, PosesInFrame, Log, SceneUpdate)}


def file_descriptor_set(message_class) -> bytes:
    """The serialized ``FileDescriptorSet`` of ``message_class``: its file after its dependencies
    (mcap-protobuf-support's), the ``data`` of the MCAP Schema record (encoding ``protobuf``)."""
    return build_file_descriptor_set(message_class).SerializeToString()
