"""The flight log: what is written is read back, Foxglove/rerun can decode it, bad input is refused."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

from flightops.errors import InputError
from flightops.flightlog import FlightLogWriter, read_log
from flightops.flightlog import channels as ch
from flightops.flightlog.synthetic import synthetic_flight

ROOT = Path(__file__).resolve().parents[1]
START = 1_700_000_000_000_000_000


@pytest.fixture(scope="module")
def flight():
    return synthetic_flight(rate_hz=100.0, seed=3)


@pytest.fixture(scope="module")
def log_path(tmp_path_factory, flight):
    path = tmp_path_factory.mktemp("log") / "flight.mcap"
    flight.write(path, start_time_ns=START, setpoints_csv="# format: flightops-setpoints/1\n")
    return path


def test_write_flight_round_trip(log_path, flight):
    log = read_log(log_path)
    assert log.recovery.complete and log.recovery.lost_bytes == 0
    for name in ("state", "setpoint", "command", "link", "mode"):
        written, read = getattr(flight, name), getattr(log, name)
        assert len(read) == len(written) > 0, name
        for field in written.__dataclass_fields__:
            a, b = getattr(written, field), getattr(read, field)
            if field == "log_time_ns":
                a = START + np.round(written.t * 1e9).astype(np.int64)
            if a.dtype == object:
                assert list(a) == list(b), (name, field)
            else:
                np.testing.assert_array_equal(a, b, err_msg=f"{name}.{field}")
    # Events: the failsafe plus one info event per mode change, with their mission times.
    kinds = list(log.events.kind)
    assert kinds.count("failsafe") == 1 and kinds.count("mode") == len(flight.mode)
    failsafe = log.events.t[log.events.kind == "failsafe"][0]
    assert failsafe == pytest.approx(flight.events.t[0], abs=1e-9)
    assert log.events.level[log.events.kind == "failsafe"][0] == 3
    # Metadata, attachments: one file is enough to review the flight.
    assert log.mission["name"] == "synthetic" and log.mission["spec"]["dwell_time"] == 1.0
    assert log.controller["gains"] == {"kp": [2.0, 2.0, 3.0]}
    assert log.vehicle["profile"] == "paper"
    assert log.software["flightops"]
    assert log.plan == flight.plan
    assert log.mission["plan_hash"] and len(log.mission["plan_hash"]) == 64
    assert log.setpoints_csv.startswith("# format: flightops-setpoints/1")
    assert log.start_time_ns == START


def test_channels_and_time_range(log_path, flight):
    log = read_log(log_path, channels=["state"], t_range=(5.0, 10.0))
    inside = (flight.state.t >= 5.0) & (flight.state.t <= 10.0)
    assert len(log.state) == inside.sum() > 0
    np.testing.assert_array_equal(log.state.position, flight.state.position[inside])
    assert len(log.setpoint) == 0 and len(log.events) == 0


def test_mcap_package_reads_the_index_and_the_schemas_decode(log_path, flight):
    """An independent reader (mcap's indexed reader) and a protobuf pool built only from the
    file's own schema records decode every channel, as Foxglove would."""
    with open(log_path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.chunk_count >= 2
        topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        assert topics[ch.TF] == "foxglove.FrameTransform" and topics[ch.STATE] == "flightops.VehicleState"
        assert topics[ch.SCENE] == "foxglove.SceneUpdate" and topics[ch.EVENTS] == "foxglove.Log"
        classes = {}
        for s in summary.schemas.values():
            pool = descriptor_pool.DescriptorPool()
            for file in descriptor_pb2.FileDescriptorSet.FromString(s.data).file:
                pool.Add(file)
            classes[s.id] = message_factory.GetMessageClass(pool.FindMessageTypeByName(s.name))
        tf = []
        scene = None
        for schema, channel, message in reader.iter_messages(topics=[ch.TF, ch.SCENE]):
            decoded = classes[schema.id].FromString(message.data)
            if channel.topic == ch.TF:
                tf.append([decoded.translation.x, decoded.translation.y, decoded.translation.z])
                assert decoded.parent_frame_id == "world" and decoded.child_frame_id == "body"
            else:
                scene = decoded
    np.testing.assert_array_equal(np.array(tf), flight.state.position)
    ids = {e.id for e in scene.entities}
    assert {"plan/workspace", "plan/obstacles/pillar", "plan/obstacles/tower", "plan/roadmap", "plan/targets",
            "plan/trajectory"} <= ids
    pillar = next(e for e in scene.entities if e.id == "plan/obstacles/pillar")
    assert pillar.cylinders[0].size.x == pytest.approx(1.0) and pillar.cylinders[0].size.z == pytest.approx(2.0)
    assert pillar.cylinders[1].size.x == pytest.approx(1.0 + 4 * 0.05)  # the +-2 sigma band


def test_rerun_loads_the_raw_mcap(log_path, flight):
    """rerun's own MCAP loader (what `rerun LOG.mcap` uses) decodes the standard channels into
    its archetypes and our messages by protobuf reflection."""
    import rerun as rr

    rows: dict[str, int] = {}
    translations = []
    for chunk in rr.chunk.McapReader(log_path).stream():
        if chunk.is_static:
            continue
        rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
        if chunk.entity_path == ch.TF:
            batch = chunk.to_record_batch()
            column = batch.column(batch.schema.get_field_index("Transform3D:translation")).to_pylist()
            translations.extend(row[0] for row in column)
    n = len(flight.state)
    assert rows[ch.TF] == rows[ch.POSE] == rows[ch.STATE] == n
    assert rows[ch.SETPOINT] == len(flight.setpoint) and rows[ch.EVENTS] == len(flight.mode) + 1
    np.testing.assert_allclose(np.array(translations), flight.state.position, rtol=0, atol=1e-5)  # float32


def test_live_writer_round_trip(tmp_path):
    path = tmp_path / "live.mcap"
    plan = synthetic_flight(duration=3.0).plan
    with FlightLogWriter(path, mission={"name": "live"}, vehicle={"profile": "paper"}, controller={"name": "pid"},
                         plan_json=json.dumps(plan), chunk_seconds=0.2) as writer:
        for k in range(300):
            t, ns = k / 100.0, START + k * 10_000_000
            writer.state(t, ns, [t, 2 * t, 1.0], np.array([1.0, 2.0, 0.0]), [1.0, 0.0, 0.0, 0.0], (0.0, 0.0, 0.1),
                         12.0 - t, thrust=7.0 if k % 2 else None)
            writer.setpoint(t, ns, [t, 2 * t, 1.0], [1.0, 2.0, 0.0], [0.0, 0.0, 0.0], 0.0, k // 100)
            writer.command(t, ns, 7.3, 0.01, -0.02, 0.0, 0.1, np.arange(9.0), np.arange(9.0) * 2)
            if k % 10 == 0:
                writer.link_stats(t, ns, 100.0, 0.005, 0.01)
            if k in (0, 150):
                writer.mode(t, ns, "takeoff" if k == 0 else "mission")
            if k == 200:
                writer.event(t, ns, "warning", "failsafe", "battery low")
        assert writer.error is None
    log = read_log(path)
    assert log.recovery.complete
    assert len(log.state) == len(log.setpoint) == len(log.command) == 300 and len(log.link) == 30
    np.testing.assert_array_equal(log.state.position[:, 1], 2 * log.state.t)
    assert np.isnan(log.state.thrust[0]) and log.state.thrust[1] == 7.0
    np.testing.assert_array_equal(log.command.estimate[5], np.arange(9.0) * 2)
    np.testing.assert_array_equal(log.setpoint.target[[0, 150, 299]], [0, 1, 2])
    assert list(log.mode.mode) == ["takeoff", "mission"]
    assert log.events.t[log.events.kind == "failsafe"][0] == pytest.approx(2.0)
    assert log.plan == plan and log.topics[ch.SCENE] == 1


def test_writer_refuses_bad_values_on_the_callers_side(tmp_path):
    with FlightLogWriter(tmp_path / "x.mcap", mission={}, vehicle={}, controller={}) as writer:
        with pytest.raises(ValueError):
            writer.event(0.0, START, "loud", "warning", "no such level")
        with pytest.raises(ValueError):
            writer.scene_from_plan({"name": "no workspace"})


def _cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "flightops", *args], capture_output=True, text=True, cwd=cwd,
                          timeout=120)


@pytest.mark.parametrize("case", ["empty", "not_mcap", "no_channels", "missing"])
def test_bad_input_is_one_message_and_exit_2(tmp_path, case):
    path = tmp_path / f"{case}.mcap"
    if case == "empty":
        path.write_bytes(b"")
    elif case == "not_mcap":
        path.write_text("t,x,y,z\n0,1,2,3\n")
    elif case == "no_channels":
        from mcap.writer import Writer

        with open(path, "wb") as stream:
            writer = Writer(stream)
            writer.start()
            channel = writer.register_channel("/camera", "json", 0)
            writer.add_message(channel, 1, b"{}", 1)
            writer.finish()
    with pytest.raises(InputError) as error:
        read_log(path)
    expected = {"empty": "an empty file", "not_mcap": "MCAP magic", "no_channels": "/camera",
                "missing": "no such file"}[case]
    assert expected in str(error.value)
    for argv in (["review", str(path), "-o", str(tmp_path / "out.rrd")], ["log", "info", str(path)],
                 ["log", "recover", str(path), "-o", str(tmp_path / "fixed.mcap")]):
        result = _cli(*argv)
        assert result.returncode == 2, (argv, result.stderr)
        lines = result.stderr.strip().splitlines()
        assert len(lines) == 1 and str(path) in lines[0] and "Traceback" not in result.stderr
        assert not (tmp_path / "out.rrd").exists() and not (tmp_path / "fixed.mcap").exists()


def test_a_plan_that_cannot_be_drawn_is_refused_before_the_log_exists(tmp_path):
    from flightops.flightlog import FlightLogWriter

    path = tmp_path / "x.mcap"
    with pytest.raises(ValueError):
        FlightLogWriter(path, mission={}, vehicle={}, controller={}, plan_json='{"format": "not a plan"}')
    assert not path.exists()


def test_a_writer_that_falls_behind_drops_the_least_important_series_first(tmp_path, monkeypatch):
    """The writer thread stalls (a disk that stops answering): the queue stays bounded, setpoints go
    first, then commands, the state last; events never; the counts are in the log."""
    import threading

    from flightops.flightlog import writer as writer_module

    limit = 3000
    monkeypatch.setattr(writer_module, "QUEUE_LIMIT", limit)
    stalled, original_add = threading.Event(), writer_module._Sink.add

    def add(self, topic, log_time_ns, data):
        stalled.wait(timeout=60)
        original_add(self, topic, log_time_ns, data)

    monkeypatch.setattr(writer_module._Sink, "add", add)
    path = tmp_path / "behind.mcap"
    writer = FlightLogWriter(path, mission={"name": "behind"}, vehicle={}, controller={})
    steps, peak = 3000, 0
    for k in range(steps):
        ns = 1_700_000_000_000_000_000 + k * 2_000_000
        t = k * 0.002
        writer.state(t, ns, [t, 0, 1], [1, 0, 0], [1, 0, 0, 0], [0, 0, 0], 12.0)
        writer.setpoint(t, ns, [t, 0, 1], [1, 0, 0], [0, 0, 0], 0.0, -1)
        writer.command(t, ns, 7.0, 0.0, 0.0, 0.0, 0.0, [0.0] * 9, [0.0] * 9)
        if k == 2500:
            writer.event(t, ns, "warning", "failsafe", "a failsafe while the writer is behind")
        peak = max(peak, writer._queue.qsize())
    assert peak <= 1.5 * limit + 10
    dropped = dict(writer.dropped)
    assert dropped["setpoint"] > dropped["command"] > dropped["state"] > 0, dropped
    stalled.set()
    writer.close()
    log = read_log(path)
    assert len(log.state) + dropped["state"] == steps
    assert len(log.setpoint) + dropped["setpoint"] == steps
    assert len(log.command) + dropped["command"] == steps
    assert json.loads(log.metadata["flightlog_dropped"]["json"]) == dropped
    texts = list(log.events.text)
    assert "a failsafe while the writer is behind" in texts
    assert sum("dropping" in x for x in texts) == 3  # once per series dropped
    # The first samples are all there: dropping starts only once the queue is full.
    assert np.all(np.diff(log.state.t[:1000]) > 0) and log.state.t[999] == pytest.approx(999 * 0.002)


def test_the_generated_schema_keeps_the_wire_format():
    """flightlog_pb2 (generated from flightlog.proto) has the fields, numbers, types and presence the
    hand-built descriptor of earlier logs had, so every log written before reads the same."""
    from google.protobuf.descriptor import FieldDescriptor as F

    from flightops.flightlog import schema

    double, sint32, string, message = F.TYPE_DOUBLE, F.TYPE_SINT32, F.TYPE_STRING, F.TYPE_MESSAGE
    vec, quat = "foxglove.Vector3", "foxglove.Quaternion"
    expected = {
        "VehicleState": [("vehicle_time", 1, double, None, False), ("position", 2, message, vec, False),
                         ("velocity", 3, message, vec, False), ("attitude", 4, message, quat, False),
                         ("body_rates", 5, message, vec, False), ("battery_voltage", 6, double, None, False),
                         ("collective_thrust", 7, double, None, True), ("vehicle_stamp", 8, double, None, True)],
        "Setpoint": [("vehicle_time", 1, double, None, False), ("position", 2, message, vec, False),
                     ("velocity", 3, message, vec, False), ("acceleration", 4, message, vec, False),
                     ("yaw", 5, double, None, False), ("target", 6, sint32, None, False)],
        "OuterLoopCommand": [("vehicle_time", 1, double, None, False), ("thrust", 2, double, None, False),
                             ("roll", 3, double, None, False), ("pitch", 4, double, None, False),
                             ("yaw", 5, double, None, False), ("yaw_rate", 6, double, None, False),
                             ("error", 7, double, None, False), ("estimate", 8, double, None, False)],
        "LinkStatistics": [("vehicle_time", 1, double, None, False), ("rate_hz", 2, double, None, False),
                           ("latency_s", 3, double, None, False), ("loss", 4, double, None, False),
                           ("clock_offset_s", 5, double, None, True)],
        "FlightMode": [("vehicle_time", 1, double, None, False), ("mode", 2, string, None, False)],
    }
    for name, fields in expected.items():
        descriptor = getattr(schema, name).DESCRIPTOR
        assert descriptor.full_name == f"flightops.{name}"
        got = [(f.name, f.number, f.type, f.message_type.full_name if f.message_type else None, f.has_presence)
               for f in descriptor.fields]
        want = [(n, k, t, m, optional or t == message) for n, k, t, m, optional in fields]
        assert got == want, name
    repeated = [f.name for f in schema.OuterLoopCommand.DESCRIPTOR.fields
                if (f.is_repeated if hasattr(f, "is_repeated") else f.label == F.LABEL_REPEATED)]
    assert repeated == ["error", "estimate"]
