"""Reading flight logs into arrays, including logs whose writer was killed.

:func:`read_log` walks the file's records front to back with ``mcap``'s :class:`StreamReader`
(one record in memory at a time) instead of trusting its index, so one path reads a healthy file
and a truncated one: every complete record is used, and the first incomplete one ends the walk. A
chunk that is damaged (it does not decompress, or fails its CRC) is skipped and the walk goes on,
so the chunks after it are kept. What was lost is reported in :attr:`FlightLog.recovery`.

The message records inside a chunk are read here by hand (opcode, length, channel id, log time):
skipping unwanted channels before a Python object is built for each message makes reading
several times faster than ``mcap``'s per-message records (``tools/bench_review.py``).

Bad input is one :class:`~flightops.errors.InputError`: a file that is empty, that is not MCAP,
or that is MCAP without any flightops channel.
"""

from __future__ import annotations

import io
import json
import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import lz4.frame
import numpy as np
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, InvalidMagic, RecordLengthLimitExceeded
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from flightops.errors import InputError
from flightops.flightlog import channels as ch
from flightops.flightlog import schema
from flightops.flightlog.series import (
    CommandSeries,
    EventSeries,
    LinkSeries,
    ModeSeries,
    SetpointSeries,
    StateSeries,
    empty,
)
from flightops.flightlog.writer import PLAN_ATTACHMENT, SETPOINTS_ATTACHMENT

MAGIC = b"\x89MCAP0\r\n"
#: The series read_log can load, by name, and the topic each comes from.
SERIES_TOPICS = {"state": ch.STATE, "setpoint": ch.SETPOINT, "command": ch.COMMAND, "link": ch.LINK,
                 "mode": ch.MODE, "events": ch.EVENTS}
_SCHEMA_OF_TOPIC = {topic: cls.DESCRIPTOR.full_name for topic, cls in ch.CHANNELS.items()}
_U16_U32_U64_U64 = struct.Struct("<HIQQ")
_OPCODE_LENGTH = struct.Struct("<BQ")


@dataclass(frozen=True)
class Recovery:
    """How much of a file could be read.

    complete: the file ends with a footer and the closing magic (a writer that finished).
    file_bytes: the file's size; readable_bytes: where the last complete record ends.
    last_log_time_ns: the newest message recovered (Unix ns), None if none.
    lost_chunk_ns: (start, end) log times of an incomplete chunk at the end, if its header survived.
    reason: why the walk stopped early ("" for a complete file).
    damaged_chunks: chunks skipped because they did not decompress or failed their CRC (the
    records after them are read).
    """

    complete: bool
    file_bytes: int
    readable_bytes: int
    messages: int
    last_log_time_ns: int | None
    lost_chunk_ns: tuple[int, int] | None = None
    reason: str = ""
    damaged_chunks: tuple["DamagedChunk", ...] = ()

    @property
    def lost_bytes(self) -> int:
        return self.file_bytes - self.readable_bytes

    def describe(self) -> str:
        damaged = "".join(f"; skipped {chunk.describe()}" for chunk in self.damaged_chunks)
        if self.complete:
            return f"complete: {self.messages} messages" + damaged
        text = (f"incomplete ({self.reason}): recovered {self.messages} messages in the first "
                f"{self.readable_bytes} of {self.file_bytes} bytes; {self.lost_bytes} bytes lost")
        if self.lost_chunk_ns is not None:
            a, b = self.lost_chunk_ns
            text += f", including a chunk of {(b - a) / 1e9:.3f} s of messages"
        return text + damaged


@dataclass(frozen=True)
class DamagedChunk:
    """A chunk that was skipped: its file offset, the log times (Unix ns) of its first and last
    message (from its header), and why it could not be read."""

    offset: int
    start_ns: int
    end_ns: int
    reason: str

    def describe(self) -> str:
        if self.start_ns == self.end_ns == 0:  # its header did not parse: its times are unknown
            return f"a damaged chunk at byte {self.offset} ({self.reason})"
        return (f"a damaged chunk at byte {self.offset} ({(self.end_ns - self.start_ns) / 1e9:.3f} s of messages: "
                f"{self.reason})")


@dataclass(frozen=True)
class FlightLog:
    """A flight log in arrays (see :mod:`flightops.flightlog.series` for each series' fields).

    mission, vehicle, controller, software: the metadata records as dicts (values with their
    types, from each record's ``json``); metadata: every metadata record as stored (str -> str);
    attachments: name -> bytes; plan: the attached plan JSON parsed (None without one);
    setpoints_csv: the attached setpoint file (None without one);
    recovery: what could be read; topics: topic -> messages in the file (every channel); start_time_ns: the flight's start (Unix ns).
    """

    path: str
    state: StateSeries
    setpoint: SetpointSeries
    command: CommandSeries
    link: LinkSeries
    mode: ModeSeries
    events: EventSeries
    mission: dict
    vehicle: dict
    controller: dict
    software: dict
    metadata: dict
    attachments: dict
    plan: dict | None
    setpoints_csv: str | None
    topics: dict
    recovery: Recovery
    start_time_ns: int | None = None
    name: str = field(default="")

    @property
    def duration(self) -> float:
        """Seconds between the first and the last state (0 without states)."""
        return float(self.state.t[-1] - self.state.t[0]) if len(self.state) else 0.0


# ------------------------------------------------------------------------------------------
# The record walk


@dataclass
class _Walk:
    schemas: dict = field(default_factory=dict)  # id -> Schema
    channels: dict = field(default_factory=dict)  # id -> Channel
    metadata: dict = field(default_factory=dict)  # name -> dict
    attachments: dict = field(default_factory=dict)  # name -> bytes
    payloads: dict = field(default_factory=dict)  # topic -> ([log_time], [bytes])
    counts: dict = field(default_factory=dict)  # channel id -> messages
    messages: int = 0
    last_log_time: int | None = None
    recovery: Recovery | None = None


def _stream(body: bytes) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(body))


def _open(path: Path):
    source = str(path)
    try:
        stream = open(path, "rb")
    except FileNotFoundError:
        raise InputError(source, "", "an existing MCAP flight log", "no such file") from None
    except IsADirectoryError:
        raise InputError(source, "", "an MCAP flight log", "a directory") from None
    except OSError as exc:
        raise InputError(source, "", "a readable MCAP flight log", exc.strerror) from None
    size = os.fstat(stream.fileno()).st_size
    head = stream.read(len(MAGIC))
    if not head:
        stream.close()
        raise InputError(source, "", "an MCAP flight log", "an empty file")
    if head != MAGIC:
        stream.close()
        raise InputError(source, "", "an MCAP file (starting with the MCAP magic bytes)",
                         f"{size} bytes starting {head!r}")
    stream.seek(0)
    return stream, size


class _ChunkParser:
    """The records inside one decompressed chunk: messages of the wanted channels kept as raw
    payloads (decoded later, per series), channels and schemas learnt."""

    def __init__(self, walk: _Walk, wanted_topics: set[str] | None):
        self.walk, self.wanted_topics = walk, wanted_topics
        self.wanted_ids: dict[int, str] = {}

    def learn_channel(self, channel: Channel) -> None:
        self.walk.channels[channel.id] = channel
        if self.wanted_topics is None or channel.topic in self.wanted_topics:
            self.wanted_ids[channel.id] = channel.topic
            self.walk.payloads.setdefault(channel.topic, ([], []))

    def take_message(self, message: Message) -> None:
        walk = self.walk
        walk.messages += 1
        walk.counts[message.channel_id] = walk.counts.get(message.channel_id, 0) + 1
        if walk.last_log_time is None or message.log_time > walk.last_log_time:
            walk.last_log_time = message.log_time
        topic = self.wanted_ids.get(message.channel_id)
        if topic is not None:
            times, blobs = walk.payloads[topic]
            times.append(message.log_time)
            blobs.append(bytes(message.data))

    def records(self, records: bytes) -> None:
        """Parse a chunk's records. Hand-inlined for messages (this loop runs once per message, and
        skipping unwanted channels before any object is built makes reading several times faster);
        channels and schemas through ``mcap``'s record classes."""
        walk = self.walk
        inner, n = 0, len(records)
        unpack_header, unpack_message = _OPCODE_LENGTH.unpack_from, _U16_U32_U64_U64.unpack_from
        payloads, count, newest, counts, wanted_ids = walk.payloads, 0, walk.last_log_time or 0, walk.counts, self.wanted_ids
        while inner + 9 <= n:
            inner_op, inner_len = unpack_header(records, inner)
            a, b = inner + 9, inner + 9 + inner_len
            if inner_op == 5:  # Opcode.MESSAGE
                channel_id, _, log_time, _ = unpack_message(records, a)
                count += 1
                counts[channel_id] = counts.get(channel_id, 0) + 1
                if log_time > newest:
                    newest = log_time
                topic = wanted_ids.get(channel_id)
                if topic is not None:
                    times, blobs = payloads[topic]
                    times.append(log_time)
                    blobs.append(records[a + 22:b])
            elif inner_op == Opcode.CHANNEL:
                self.learn_channel(Channel.read(_stream(records[a:b])))
            elif inner_op == Opcode.SCHEMA:
                schema_record = Schema.read(_stream(records[a:b]))
                walk.schemas[schema_record.id] = schema_record
            inner = b
        walk.messages += count
        if count:
            walk.last_log_time = newest


class _RecordReader(StreamReader):
    """``mcap``'s :class:`StreamReader`, passing over the message index records.

    A flight log has one message index per channel and chunk, with an entry per message, which
    the stock reader parses into Python tuples: reading a 10-minute, 100 Hz flight took 1.25 s
    with them and 1.03 s without (the whole-file reader this replaced: 0.91 s), for an index the
    walk never uses (it reads every chunk anyway). If a later ``mcap`` renames the hook, the override is simply
    unused and reading is only slower.
    """

    #: The record being read (or the last read): where it starts (its opcode byte) and ends, bytes
    #: into the file, and its opcode.
    record_offset, record_end, record_opcode = 0, len(MAGIC), 0

    def __init__(self, stream, *, base: int = 0, **options):
        super().__init__(stream, **options)
        self.base = base  #: where in the file this reader started (a reader restarted past a damaged chunk)

    def _read_record(self, opcode: int, length: int):
        self.record_offset = self.base + self._stream.count - 9
        self.record_end = self.base + self._stream.count + length
        self.record_opcode = opcode
        if opcode == Opcode.MESSAGE_INDEX:
            self._stream.read(length)
            return None
        return super()._read_record(opcode, length)


def _walk(path: Path, wanted_topics: set[str] | None) -> _Walk:
    """Every record of the file, front to back, through ``mcap``'s :class:`StreamReader` (one
    record in memory at a time; the index at the end is not needed, so a truncated file reads).

    A chunk that does not decompress, fails its CRC, or whose own header does not parse (while
    its record length still fits the file) is skipped and listed in :attr:`Recovery.damaged_chunks`;
    the walk goes on with the next record (a new reader from the record's end). The walk ends at
    the footer, or at the first record that is cut short (a killed writer) or whose length runs past
    the file's end: what was read until then is kept.
    """
    stream, size = _open(path)
    walk = _Walk()
    parser = _ChunkParser(walk, wanted_topics)
    complete, reason, lost_chunk, readable = False, "", None, len(MAGIC)
    damaged: list[DamagedChunk] = []
    reader = _RecordReader(stream, emit_chunks=True, record_size_limit=size)
    records = iter(reader.records)
    with stream:
        while True:
            try:
                record = next(records)
            except StopIteration:
                complete = True
                readable = size
                break
            except InvalidMagic:
                reason = "the closing magic bytes are missing"
                readable = reader.record_end
                break
            except (EndOfFile, RecordLengthLimitExceeded, struct.error, UnicodeDecodeError, ValueError) as exc:
                if (reader.record_opcode == Opcode.CHUNK and reader.record_end <= size
                        and stream.tell() <= reader.record_end and not isinstance(exc, RecordLengthLimitExceeded)):
                    # the chunk's own header is damaged but its length holds: skip it, read on after it
                    damaged.append(DamagedChunk(offset=reader.record_offset, start_ns=0, end_ns=0,
                                                reason=f"unreadable chunk header ({type(exc).__name__})"))
                    reader, records = _restart(stream, reader.record_end, size)
                    continue
                if reader.record_opcode == Opcode.FOOTER and reader.record_end <= stream.tell():
                    reason, readable = "the closing magic bytes are missing", reader.record_end
                    break
                readable, reason, lost_chunk = _where_it_stopped(reader, stream, size, exc)
                break
            if isinstance(record, Chunk):
                try:
                    parser.records(_decompress(record))
                except (ValueError, struct.error, EndOfFile) as exc:  # bad data; a CRC-less chunk's records cut
                    if reader.record_end > size:  # the last record, cut short: a truncated file, not a damaged chunk
                        reason = "the file ends inside a chunk record"
                        lost_chunk = (record.message_start_time, record.message_end_time)
                        readable = reader.record_offset
                        break
                    damaged.append(DamagedChunk(offset=reader.record_offset, start_ns=record.message_start_time,
                                                end_ns=record.message_end_time, reason=str(exc) or type(exc).__name__))
                    if stream.tell() != reader.record_end:  # a damaged length inside it read past its end
                        reader, records = _restart(stream, reader.record_end, size)
                        continue
            elif isinstance(record, Message):
                parser.take_message(record)
            elif isinstance(record, Channel):
                parser.learn_channel(record)
            elif isinstance(record, Schema):
                walk.schemas[record.id] = record
            elif isinstance(record, Metadata):
                walk.metadata[record.name] = dict(record.metadata)
            elif isinstance(record, Attachment):
                walk.attachments[record.name] = bytes(record.data)
            readable = stream.tell()
    walk.recovery = Recovery(complete=complete, file_bytes=size, readable_bytes=readable,
                             messages=walk.messages, last_log_time_ns=walk.last_log_time,
                             lost_chunk_ns=None if lost_chunk is None else (int(lost_chunk[0]), int(lost_chunk[1])),
                             reason=reason, damaged_chunks=tuple(damaged))
    return walk


def _restart(stream, offset: int, size: int):
    """A new record reader at ``offset`` (past a damaged chunk), and its record iterator."""
    stream.seek(offset)
    reader = _RecordReader(stream, base=offset, skip_magic=True, emit_chunks=True, record_size_limit=size)
    return reader, iter(reader.records)


def _where_it_stopped(reader: "_RecordReader", stream, size: int, exc: Exception):
    """(readable bytes, reason, lost chunk times) when the walk cannot read the next record."""
    position = stream.tell()
    if isinstance(exc, RecordLengthLimitExceeded):
        return position - 9, f"the file ends inside the record at byte {position - 9} ({exc})", None
    if reader.record_end <= position and position - reader.record_end < 9:  # in the header after a whole record
        return reader.record_end, ("the file ends without a footer" if position == reader.record_end
                                   else "the file ends inside a record header"), None
    start = reader.record_offset
    detail = "" if isinstance(exc, (EndOfFile, struct.error)) else f" ({type(exc).__name__}: {exc})"
    return start, f"the file ends inside a {_opcode_name(reader.record_opcode)} record{detail}", \
        _chunk_times_at(stream, start, size)


def _chunk_times_at(stream, offset: int, size: int) -> tuple[int, int] | None:
    """(start, end) log times of a chunk record cut short at ``offset``, if its header survived."""
    if offset + 9 + 16 > size:
        return None
    stream.seek(offset)
    opcode = stream.read(1)
    if opcode != bytes([Opcode.CHUNK]):
        return None
    stream.seek(offset + 9)
    return struct.unpack("<QQ", stream.read(16))


def _require_our_channels(walk: _Walk, path: Path) -> None:
    ours = {c.topic for c in walk.channels.values()
            if c.topic in ch.OUR_TOPICS and walk.schemas.get(c.schema_id) is not None
            and walk.schemas[c.schema_id].name == _SCHEMA_OF_TOPIC[c.topic]}
    if not ours and not walk.channels and walk.recovery is not None and not walk.recovery.complete:
        raise InputError(str(path), "", "a flight log with at least one complete chunk",
                         f"a file that ends after {walk.recovery.readable_bytes} bytes, before its first chunk")
    if not ours:
        found = sorted({c.topic for c in walk.channels.values()})
        raise InputError(str(path), "channels", "a flightops flight log (channels " + ", ".join(ch.OUR_TOPICS) + ")",
                         ("channels " + ", ".join(found)) if found else "no channels")


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower()
    except ValueError:
        return f"unknown (0x{opcode:02x})"


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == "zstd":
        try:
            raw = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
        except zstandard.ZstdError as exc:
            raise ValueError(f"zstd: {exc}") from None
    elif chunk.compression == "lz4":  # other tools write lz4 (the mcap CLI's default)
        try:
            raw = lz4.frame.decompress(chunk.data)
        except RuntimeError as exc:
            raise ValueError(f"lz4: {exc}") from None
    elif chunk.compression == "":
        raw = bytes(chunk.data)
    else:
        raise ValueError(f"unknown compression {chunk.compression!r}")
    if chunk.uncompressed_crc and zlib.crc32(raw) != chunk.uncompressed_crc:
        raise ValueError("CRC mismatch")
    return raw


# ------------------------------------------------------------------------------------------
# Decoding our channels into arrays


def _decode_state(blobs, times) -> StateSeries:
    parse = schema.VehicleState.FromString
    nan = float("nan")
    rows = []
    for blob in blobs:
        m = parse(blob)
        p, v, q, w = m.position, m.velocity, m.attitude, m.body_rates
        rows.append((m.vehicle_time, p.x, p.y, p.z, v.x, v.y, v.z, q.w, q.x, q.y, q.z, w.x, w.y, w.z,
                     m.battery_voltage, m.collective_thrust if m.HasField("collective_thrust") else nan,
                     m.vehicle_stamp if m.HasField("vehicle_stamp") else nan))
    a = np.array(rows, dtype=float).reshape(-1, 17)
    return StateSeries(t=a[:, 0], position=a[:, 1:4], velocity=a[:, 4:7], quaternion_wxyz=a[:, 7:11],
                       body_rates=a[:, 11:14], battery_v=a[:, 14], thrust=a[:, 15], vehicle_stamp=a[:, 16],
                       log_time_ns=np.array(times, dtype=np.int64))


def _decode_setpoint(blobs, times) -> SetpointSeries:
    parse = schema.Setpoint.FromString
    rows = []
    for blob in blobs:
        m = parse(blob)
        p, v, a = m.position, m.velocity, m.acceleration
        rows.append((m.vehicle_time, p.x, p.y, p.z, v.x, v.y, v.z, a.x, a.y, a.z, m.yaw, m.target))
    a = np.array(rows, dtype=float).reshape(-1, 12)
    return SetpointSeries(t=a[:, 0], position=a[:, 1:4], velocity=a[:, 4:7], acceleration=a[:, 7:10], yaw=a[:, 10],
                          target=a[:, 11].astype(np.int64), log_time_ns=np.array(times, dtype=np.int64))


def _nine(values) -> list:
    values = list(values)
    return (values + [float("nan")] * 9)[:9]


def _decode_command(blobs, times) -> CommandSeries:
    parse = schema.OuterLoopCommand.FromString
    rows, errors, estimates = [], [], []
    regular = True  # every message has 9 errors and 9 estimates: flat lists, one reshape
    for blob in blobs:
        m = parse(blob)
        rows.append((m.vehicle_time, m.thrust, m.roll, m.pitch, m.yaw, m.yaw_rate))
        e, x = m.error, m.estimate
        if regular and len(e) == 9 and len(x) == 9:
            errors.extend(e)
            estimates.extend(x)
        else:
            if regular:
                regular = False
                errors = [errors[k:k + 9] for k in range(0, len(errors), 9)]
                estimates = [estimates[k:k + 9] for k in range(0, len(estimates), 9)]
            errors.append(_nine(e))
            estimates.append(_nine(x))
    a = np.array(rows, dtype=float).reshape(-1, 6)
    return CommandSeries(t=a[:, 0], thrust=a[:, 1], roll=a[:, 2], pitch=a[:, 3], yaw=a[:, 4], yaw_rate=a[:, 5],
                         error=np.array(errors, dtype=float).reshape(-1, 9),
                         estimate=np.array(estimates, dtype=float).reshape(-1, 9),
                         log_time_ns=np.array(times, dtype=np.int64))


def _decode_link(blobs, times) -> LinkSeries:
    parse = schema.LinkStatistics.FromString
    nan = float("nan")
    rows = [(m.vehicle_time, m.rate_hz, m.latency_s, m.loss, m.clock_offset_s if m.HasField("clock_offset_s") else nan)
            for m in map(parse, blobs)]
    a = np.array(rows, dtype=float).reshape(-1, 5)
    return LinkSeries(t=a[:, 0], rate_hz=a[:, 1], latency_s=a[:, 2], loss=a[:, 3], clock_offset_s=a[:, 4],
                      log_time_ns=np.array(times, dtype=np.int64))


def _decode_mode(blobs, times) -> ModeSeries:
    messages = [schema.FlightMode.FromString(b) for b in blobs]
    return ModeSeries(t=np.array([m.vehicle_time for m in messages], dtype=float),
                      mode=np.array([m.mode for m in messages], dtype=object),
                      log_time_ns=np.array(times, dtype=np.int64))


def _decode_events(blobs, times, clock: tuple[np.ndarray, np.ndarray] | None, start_ns: int | None) -> EventSeries:
    messages = [schema.Log.FromString(b) for b in blobs]
    log_time = np.array(times, dtype=np.int64)
    return EventSeries(t=vehicle_time_of(log_time, clock, start_ns),
                       level=np.array([m.level for m in messages], dtype=np.int64),
                       kind=np.array([m.name for m in messages], dtype=object),
                       text=np.array([m.message for m in messages], dtype=object), log_time_ns=log_time)


def vehicle_time_of(log_time_ns: np.ndarray, clock: tuple[np.ndarray, np.ndarray] | None,
                    start_ns: int | None) -> np.ndarray:
    """Mission time (s) of messages that carry none (foxglove.Log events), from their log times.

    ``clock`` is (log_time_ns, t) of a series that has both (the state): the offset t - log_time
    of the nearest earlier sample is applied (the first sample's before it), which is exact when
    the two clocks differ by a constant. Without a clock, time counts from ``start_ns``.
    """
    log_time_ns = np.asarray(log_time_ns, dtype=np.int64)
    if clock is not None and len(clock[0]):
        ref_ns, ref_t = clock
        k = np.clip(np.searchsorted(ref_ns, log_time_ns, side="right") - 1, 0, len(ref_ns) - 1)
        return ref_t[k] + (log_time_ns - ref_ns[k]) / 1e9
    base = start_ns if start_ns is not None else (int(log_time_ns.min()) if len(log_time_ns) else 0)
    return (log_time_ns - base) / 1e9


_DECODERS = {"state": _decode_state, "setpoint": _decode_setpoint, "command": _decode_command,
             "link": _decode_link, "mode": _decode_mode}
_TYPES = {"state": StateSeries, "setpoint": SetpointSeries, "command": CommandSeries, "link": LinkSeries,
          "mode": ModeSeries, "events": EventSeries}


def _record(metadata: dict, name: str) -> dict:
    record = metadata.get(name)
    if record is None:
        return {}
    if "json" in record:
        try:
            value = json.loads(record["json"])
            if isinstance(value, dict):
                return value
        except ValueError:
            pass
    return {k: v for k, v in record.items() if k != "json"}


def read_log(path, channels=None, t_range: tuple[float, float] | None = None) -> FlightLog:
    """Load a flight log into arrays.

    Parameters
    ----------
    path
        The ``.mcap`` file; a truncated one (a killed writer) is read up to its last complete
        record, and :attr:`FlightLog.recovery` says what was lost.
    channels
        Names of the series to load (``"state"``, ``"setpoint"``, ``"command"``, ``"link"``,
        ``"mode"``, ``"events"``); default all. The others are empty.
    t_range
        (t0, t1): keep the samples with t0 <= t <= t1 (mission time, s).

    Raises
    ------
    InputError
        The file is missing, empty, not MCAP, or has none of the flightops channels.
    """
    path = Path(path)
    names = list(SERIES_TOPICS) if channels is None else list(channels)
    unknown = [n for n in names if n not in SERIES_TOPICS]
    if unknown:
        raise InputError("channels", unknown[0], "one of " + ", ".join(SERIES_TOPICS), unknown[0])
    wanted = {SERIES_TOPICS[n] for n in names}
    if "events" in names:
        wanted.add(ch.STATE)  # the clock that gives events their mission time
    walk = _walk(path, wanted)
    _require_our_channels(walk, path)
    flightlog_meta = _record(walk.metadata, "flightlog")
    start_ns = flightlog_meta.get("start_time_ns")
    series = {}
    for name in ("state", "setpoint", "command", "link", "mode"):
        times, blobs = walk.payloads.get(SERIES_TOPICS[name], ([], []))
        series[name] = _DECODERS[name](blobs, times) if (name in names and blobs) else empty(_TYPES[name])
    state = series["state"]
    if "events" in names and ch.STATE in walk.payloads and not len(state):
        times, blobs = walk.payloads[ch.STATE]
        state_clock = _decode_state(blobs, times) if blobs else state
    else:
        state_clock = state
    times, blobs = walk.payloads.get(ch.EVENTS, ([], []))
    clock = (state_clock.log_time_ns, state_clock.t) if len(state_clock) else None
    series["events"] = (_decode_events(blobs, times, clock, start_ns) if ("events" in names and blobs)
                        else empty(EventSeries))
    if "state" not in names:
        series["state"] = empty(StateSeries)
    if t_range is not None:
        t0, t1 = float(t_range[0]), float(t_range[1])
        series = {k: s.select((s.t >= t0) & (s.t <= t1)) for k, s in series.items()}
    plan = None
    if PLAN_ATTACHMENT in walk.attachments:
        try:
            plan = json.loads(walk.attachments[PLAN_ATTACHMENT].decode("utf-8"))
        except (UnicodeDecodeError, ValueError):
            raise InputError(str(path), f"attachment {PLAN_ATTACHMENT}", "a Plan JSON document", "undecodable") from None
    setpoints_csv = walk.attachments.get(SETPOINTS_ATTACHMENT)
    counts = {c.topic: walk.counts.get(cid, 0) for cid, c in walk.channels.items()}
    return FlightLog(path=str(path), mission=_record(walk.metadata, "mission"), vehicle=_record(walk.metadata, "vehicle"),
                     controller=_record(walk.metadata, "controller"), software=_record(walk.metadata, "software"),
                     metadata=walk.metadata, attachments=walk.attachments, plan=plan,
                     setpoints_csv=None if setpoints_csv is None else setpoints_csv.decode("utf-8", "replace"),
                     topics=counts, recovery=walk.recovery, start_time_ns=start_ns, name=path.stem, **series)
