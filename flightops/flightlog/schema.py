"""The protobuf messages of a flight log, and the MCAP schema records that describe them.

Standard channels use the Foxglove schemas (``foxglove.FrameTransform``, ``foxglove.PoseInFrame``,
``foxglove.PosesInFrame``, ``foxglove.Log``, ``foxglove.SceneUpdate``), so Foxglove and rerun show
them without help. What has no Foxglove schema is defined here, in the proto3 package
``flightops`` (file ``flightops/flightlog.proto``), built at import time from a
``FileDescriptorProto`` because no ``protoc`` is needed that way:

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
    of messages lost, 0..1), clock_offset_s (s, optional: host clock minus vehicle clock, the
    smallest receive time minus vehicle_stamp over the last 10 s: the offset plus the fastest
    delivery).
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

from functools import lru_cache

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.descriptor import FileDescriptor

from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
from foxglove_schemas_protobuf.Quaternion_pb2 import DESCRIPTOR as _QUATERNION_FILE
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.Vector3_pb2 import DESCRIPTOR as _VECTOR3_FILE

PROTO_FILE = "flightops/flightlog.proto"
PACKAGE = "flightops"

_F = descriptor_pb2.FieldDescriptorProto
_DOUBLE, _SINT32, _STRING, _MESSAGE = _F.TYPE_DOUBLE, _F.TYPE_SINT32, _F.TYPE_STRING, _F.TYPE_MESSAGE
_REPEATED, _OPTIONAL = _F.LABEL_REPEATED, _F.LABEL_OPTIONAL
_VEC, _QUAT = ".foxglove.Vector3", ".foxglove.Quaternion"

#: Our messages: name -> fields (name, number, type, type_name or None, label, proto3 optional).
_MESSAGES: dict[str, tuple[tuple, ...]] = {
    "VehicleState": (
        ("vehicle_time", 1, _DOUBLE, None, _OPTIONAL, False),
        ("position", 2, _MESSAGE, _VEC, _OPTIONAL, False),
        ("velocity", 3, _MESSAGE, _VEC, _OPTIONAL, False),
        ("attitude", 4, _MESSAGE, _QUAT, _OPTIONAL, False),
        ("body_rates", 5, _MESSAGE, _VEC, _OPTIONAL, False),
        ("battery_voltage", 6, _DOUBLE, None, _OPTIONAL, False),
        ("collective_thrust", 7, _DOUBLE, None, _OPTIONAL, True),
        ("vehicle_stamp", 8, _DOUBLE, None, _OPTIONAL, True),
    ),
    "Setpoint": (
        ("vehicle_time", 1, _DOUBLE, None, _OPTIONAL, False),
        ("position", 2, _MESSAGE, _VEC, _OPTIONAL, False),
        ("velocity", 3, _MESSAGE, _VEC, _OPTIONAL, False),
        ("acceleration", 4, _MESSAGE, _VEC, _OPTIONAL, False),
        ("yaw", 5, _DOUBLE, None, _OPTIONAL, False),
        ("target", 6, _SINT32, None, _OPTIONAL, False),
    ),
    "OuterLoopCommand": (
        ("vehicle_time", 1, _DOUBLE, None, _OPTIONAL, False),
        ("thrust", 2, _DOUBLE, None, _OPTIONAL, False),
        ("roll", 3, _DOUBLE, None, _OPTIONAL, False),
        ("pitch", 4, _DOUBLE, None, _OPTIONAL, False),
        ("yaw", 5, _DOUBLE, None, _OPTIONAL, False),
        ("yaw_rate", 6, _DOUBLE, None, _OPTIONAL, False),
        ("error", 7, _DOUBLE, None, _REPEATED, False),
        ("estimate", 8, _DOUBLE, None, _REPEATED, False),
    ),
    "LinkStatistics": (
        ("vehicle_time", 1, _DOUBLE, None, _OPTIONAL, False),
        ("rate_hz", 2, _DOUBLE, None, _OPTIONAL, False),
        ("latency_s", 3, _DOUBLE, None, _OPTIONAL, False),
        ("loss", 4, _DOUBLE, None, _OPTIONAL, False),
        ("clock_offset_s", 5, _DOUBLE, None, _OPTIONAL, True),
    ),
    "FlightMode": (
        ("vehicle_time", 1, _DOUBLE, None, _OPTIONAL, False),
        ("mode", 2, _STRING, None, _OPTIONAL, False),
    ),
}


def file_descriptor_proto() -> descriptor_pb2.FileDescriptorProto:
    """``flightops/flightlog.proto`` as a ``FileDescriptorProto`` (proto3)."""
    proto = descriptor_pb2.FileDescriptorProto(name=PROTO_FILE, package=PACKAGE, syntax="proto3",
                                               dependency=[_VECTOR3_FILE.name, _QUATERNION_FILE.name])
    for name, fields in _MESSAGES.items():
        message = proto.message_type.add(name=name)
        for field_name, number, kind, type_name, label, optional in fields:
            field = message.field.add(name=field_name, number=number, type=kind, label=label, json_name=field_name)
            if type_name:
                field.type_name = type_name
            if optional:  # proto3 `optional`: a synthetic one-field oneof gives presence
                field.proto3_optional = True
                field.oneof_index = len(message.oneof_decl)
                message.oneof_decl.add(name=f"_{field_name}")
    return proto


@lru_cache(maxsize=1)
def _pool() -> descriptor_pool.DescriptorPool:
    # A private pool: our file and the two Foxglove files it imports, nothing global.
    pool = descriptor_pool.DescriptorPool()
    for dependency in (_VECTOR3_FILE, _QUATERNION_FILE):
        proto = descriptor_pb2.FileDescriptorProto()
        dependency.CopyToProto(proto)
        pool.Add(proto)
    pool.Add(file_descriptor_proto())
    return pool


def _message_class(name: str):
    return message_factory.GetMessageClass(_pool().FindMessageTypeByName(f"{PACKAGE}.{name}"))


VehicleState = _message_class("VehicleState")
Setpoint = _message_class("Setpoint")
OuterLoopCommand = _message_class("OuterLoopCommand")
LinkStatistics = _message_class("LinkStatistics")
FlightMode = _message_class("FlightMode")

#: Every message class a flight log uses, by its full protobuf name.
MESSAGE_CLASSES = {cls.DESCRIPTOR.full_name: cls for cls in (
    VehicleState, Setpoint, OuterLoopCommand, LinkStatistics, FlightMode,
    FrameTransform, PoseInFrame, PosesInFrame, Log, SceneUpdate)}


def file_descriptor_set(message_class) -> bytes:
    """The serialized ``FileDescriptorSet`` of ``message_class``: its file after its dependencies.

    This is the ``data`` of the MCAP Schema record (encoding ``protobuf``) for its channel.
    """
    result = descriptor_pb2.FileDescriptorSet()
    seen: set[str] = set()

    def add(file: FileDescriptor) -> None:
        for dependency in file.dependencies:
            if dependency.name not in seen:
                add(dependency)
        if file.name not in seen:
            seen.add(file.name)
            file.CopyToProto(result.file.add())

    add(message_class.DESCRIPTOR.file)
    return result.SerializeToString()
