"""The channels of a flight log (topic, schema) and the encoder that turns values into messages.

=================  ==========================  ============================================
topic              schema                      what
=================  ==========================  ============================================
/vehicle/state     flightops.VehicleState      state at the state rate
/tf                foxglove.FrameTransform     world -> body, at the state rate
/vehicle/pose      foxglove.PoseInFrame        vehicle pose in ``world``, at the state rate
/setpoint          flightops.Setpoint          each setpoint sent (a setpoint-file row)
/command           flightops.OuterLoopCommand  each outer-loop command
/link              flightops.LinkStatistics    link rate, latency and loss
/mode              flightops.FlightMode        flight-mode changes
/events            foxglove.Log                mode changes, failsafes, warnings
/plan/targets      foxglove.PosesInFrame       the plan's target points
/plan/scene        foxglove.SceneUpdate        workspace, obstacles, roadmap, sensor spheres
=================  ==========================  ============================================

Frames: ``world`` (ENU) and ``body`` (FLU).
"""

from __future__ import annotations


from flightops.flightlog import schema

WORLD_FRAME = "world"
BODY_FRAME = "body"

STATE = "/vehicle/state"
TF = "/tf"
POSE = "/vehicle/pose"
SETPOINT = "/setpoint"
COMMAND = "/command"
LINK = "/link"
MODE = "/mode"
EVENTS = "/events"
TARGETS = "/plan/targets"
SCENE = "/plan/scene"

#: topic -> message class, in the order channels are registered.
CHANNELS = {
    STATE: schema.VehicleState,
    TF: schema.FrameTransform,
    POSE: schema.PoseInFrame,
    SETPOINT: schema.Setpoint,
    COMMAND: schema.OuterLoopCommand,
    LINK: schema.LinkStatistics,
    MODE: schema.FlightMode,
    EVENTS: schema.Log,
    TARGETS: schema.PosesInFrame,
    SCENE: schema.SceneUpdate,
}

#: The channels that make an MCAP file a flightops flight log (any one of them suffices).
OUR_TOPICS = (STATE, SETPOINT, COMMAND, LINK, MODE)


def _stamp(timestamp, log_time_ns: int) -> None:
    timestamp.seconds, timestamp.nanos = divmod(int(log_time_ns), 1_000_000_000)


def _vec(target, values) -> None:
    target.x, target.y, target.z = values[0], values[1], values[2]


class MessageEncoder:
    """Serializes values into the channels' protobuf messages.

    It reuses one message object per kind, so it is fast and not thread-safe: the writer thread
    owns one. Arguments are plain sequences of floats (lists, tuples or arrays).
    """

    def __init__(self) -> None:
        self._state = schema.VehicleState()
        self._tf = schema.FrameTransform(parent_frame_id=WORLD_FRAME, child_frame_id=BODY_FRAME)
        self._pose = schema.PoseInFrame(frame_id=WORLD_FRAME)
        self._setpoint = schema.Setpoint()
        self._command = schema.OuterLoopCommand()
        self._link = schema.LinkStatistics()
        self._mode = schema.FlightMode()
        self._log = schema.Log()

    def state(self, t, log_time_ns, position, velocity, quaternion_wxyz, body_rates, battery_v, thrust=None,
              vehicle_stamp=None):
        """The /vehicle/state, /tf and /vehicle/pose messages, serialized (3 bytes objects)."""
        m = self._state
        m.vehicle_time = t
        _vec(m.position, position)
        _vec(m.velocity, velocity)
        w, x, y, z = quaternion_wxyz[0], quaternion_wxyz[1], quaternion_wxyz[2], quaternion_wxyz[3]
        q = m.attitude
        q.w, q.x, q.y, q.z = w, x, y, z
        _vec(m.body_rates, body_rates)
        m.battery_voltage = battery_v
        if thrust is None or thrust != thrust:  # None or NaN: not reported
            m.ClearField("collective_thrust")
        else:
            m.collective_thrust = thrust
        if vehicle_stamp is None or vehicle_stamp != vehicle_stamp:
            m.ClearField("vehicle_stamp")
        else:
            m.vehicle_stamp = vehicle_stamp
        state = m.SerializeToString()
        tf = self._tf
        _stamp(tf.timestamp, log_time_ns)
        _vec(tf.translation, position)
        r = tf.rotation
        r.w, r.x, r.y, r.z = w, x, y, z
        pose = self._pose
        _stamp(pose.timestamp, log_time_ns)
        _vec(pose.pose.position, position)
        o = pose.pose.orientation
        o.w, o.x, o.y, o.z = w, x, y, z
        return state, tf.SerializeToString(), pose.SerializeToString()

    def setpoint(self, t, position, velocity, acceleration, yaw, target) -> bytes:
        m = self._setpoint
        m.vehicle_time = t
        _vec(m.position, position)
        _vec(m.velocity, velocity)
        _vec(m.acceleration, acceleration)
        m.yaw = yaw
        m.target = int(target)
        return m.SerializeToString()

    def command(self, t, thrust, roll, pitch, yaw, yaw_rate, error, estimate) -> bytes:
        m = self._command
        m.vehicle_time = t
        m.thrust, m.roll, m.pitch, m.yaw, m.yaw_rate = thrust, roll, pitch, yaw, yaw_rate
        del m.error[:]
        m.error.extend(error)
        del m.estimate[:]
        m.estimate.extend(estimate)
        return m.SerializeToString()

    def link(self, t, rate_hz, latency_s, loss, clock_offset_s=None) -> bytes:
        m = self._link
        m.vehicle_time, m.rate_hz, m.latency_s, m.loss = t, rate_hz, latency_s, loss
        if clock_offset_s is None or clock_offset_s != clock_offset_s:
            m.ClearField("clock_offset_s")
        else:
            m.clock_offset_s = clock_offset_s
        return m.SerializeToString()

    def mode(self, t, mode: str) -> bytes:
        m = self._mode
        m.vehicle_time, m.mode = t, str(mode)
        return m.SerializeToString()

    def event(self, log_time_ns, level: int, kind: str, text: str) -> bytes:
        m = self._log
        _stamp(m.timestamp, log_time_ns)
        m.level, m.name, m.message = int(level), str(kind), str(text)
        return m.SerializeToString()


