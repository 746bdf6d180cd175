"""A minimal ULog writer for tests, written from PX4's documented file format
(https://docs.px4.io/main/en/dev_log/ulog_file_format.html), not from pyulog or flightops.

It writes what PX4's logger writes for a flight: the 16-byte header (magic, version 1, start
timestamp), the flag bits message, one format message per topic, info and parameter messages,
then per topic an "add logged message" subscription and its data messages, and logged strings, in
timestamp order. Fields are packed with no padding (a reader must follow the format message).
"""

from __future__ import annotations

import struct

MAGIC = b"ULog\x01\x12\x35"
_TYPES = {"int8_t": "b", "uint8_t": "B", "int16_t": "h", "uint16_t": "H", "int32_t": "i", "uint32_t": "I",
          "int64_t": "q", "uint64_t": "Q", "float": "f", "double": "d", "bool": "?", "char": "c"}


def _message(kind: bytes, body: bytes) -> bytes:
    return struct.pack("<HB", len(body), kind[0]) + body


def _key_value(kind: bytes, type_name: str, key: str, value) -> bytes:
    if type_name == "char":
        data = value.encode("utf-8")
        key_text = f"char[{len(data)}] {key}"
    else:
        data = struct.pack("<" + _TYPES[type_name], value)
        key_text = f"{type_name} {key}"
    key_bytes = key_text.encode("ascii")
    return _message(kind, struct.pack("<B", len(key_bytes)) + key_bytes + data)


def _field_codes(fields: list[tuple[str, str]]) -> tuple[str, list[tuple[str, int]]]:
    """struct format of a topic's packed fields, and (name, count) per field."""
    codes, layout = "<", []
    for type_name, name in fields:
        count = 1
        if "[" in type_name:
            type_name, count = type_name[:-1].split("[")
            count = int(count)
        codes += _TYPES[type_name] * count
        layout.append((name, count))
    return codes, layout


def write_ulog(path, *, start_us: int, topics: dict, info: dict | None = None, parameters: dict | None = None,
               messages: list[tuple[int, int, str]] = ()) -> None:
    """Write a ULog file.

    topics: name -> (fields, rows): fields a list of (type, name) with ``uint64_t timestamp`` first,
    e.g. ``("float[4]", "q")``; rows a list of dicts name -> value (a sequence for an array field).
    info: key -> str; parameters: name -> int (int32_t) or float; messages: (timestamp_us, level
    0-7, text), written as PX4 does, the level as the character '0'..'7'.
    """
    out = bytearray(MAGIC + b"\x01" + struct.pack("<Q", start_us))
    out += _message(b"B", bytes(16) + struct.pack("<QQQ", 0, 0, 0))
    for name, (fields, _) in topics.items():
        text = name + ":" + "".join(f"{t} {n};" for t, n in fields)
        out += _message(b"F", text.encode("ascii"))
    for key, value in (info or {}).items():
        out += _key_value(b"I", "char", key, str(value))
    for key, value in (parameters or {}).items():
        out += _key_value(b"P", "int32_t" if isinstance(value, int) else "float", key, value)
    records = []
    for msg_id, (name, (fields, rows)) in enumerate(topics.items()):
        out += _message(b"A", struct.pack("<BH", 0, msg_id) + name.encode("ascii"))
        codes, layout = _field_codes(fields)
        packer = struct.Struct(codes)
        for row in rows:
            values = []
            for field_name, count in layout:
                value = row[field_name]
                values.extend(value if count > 1 else [value])
            records.append((int(row["timestamp"]), _message(b"D", struct.pack("<H", msg_id) + packer.pack(*values))))
    for timestamp, level, text in messages:
        body = struct.pack("<BQ", ord("0") + level, timestamp) + text.encode("utf-8")
        records.append((int(timestamp), _message(b"L", body)))
    records.sort(key=lambda r: r[0])
    for _, record in records:
        out += record
    with open(path, "wb") as stream:
        stream.write(bytes(out))
