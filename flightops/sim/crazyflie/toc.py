"""Tables of contents (log variables, parameters) in the version-2 TOC protocol.

Both the log port and the parameter port answer the same two requests on channel 0:

- info ``[0x03]`` -> ``[0x03, count:u16, crc:u32, ...]``
- item ``[0x02, id:u16]`` -> ``[0x02, id:u16, type, group\\0, name\\0]``

cflib caches a downloaded TOC in a file named after the CRC alone, so the CRC must change whenever
the content does: it is the CRC-32 (``zlib.crc32``) of every entry's type byte, group and name. The
firmware derives its CRC from the content too (a hash over the entries), so a cache hit means the
same table.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from typing import Sequence

CMD_ITEM_V2 = 0x02
CMD_INFO_V2 = 0x03

#: The longest ``group`` + ``name`` a TOC item reply can carry (30 bytes minus the framing).
MAX_NAME_CHARS = 24


@dataclass(frozen=True)
class TocEntry:
    """One named variable: ``group.name`` and the type byte the TOC reports for it."""

    ident: int
    group: str
    name: str
    type_byte: int

    @property
    def full_name(self) -> str:
        return f"{self.group}.{self.name}"

    def item_payload(self) -> bytes:
        return (struct.pack("<BHB", CMD_ITEM_V2, self.ident, self.type_byte)
                + self.group.encode("ascii") + b"\0" + self.name.encode("ascii") + b"\0")


class Toc:
    """An ordered table of entries with its content-derived CRC."""

    def __init__(self, entries: Sequence[TocEntry]):
        for index, entry in enumerate(entries):
            if entry.ident != index:
                raise ValueError(f"TOC entry {entry.full_name} has id {entry.ident}, expected {index}")
            if len(entry.group) + len(entry.name) > MAX_NAME_CHARS:
                raise ValueError(f"TOC name {entry.full_name} is longer than {MAX_NAME_CHARS} characters")
        names = [entry.full_name for entry in entries]
        if len(set(names)) != len(names):
            raise ValueError("TOC names must be unique")
        self.entries = tuple(entries)
        self.by_name = {entry.full_name: entry for entry in entries}
        content = b"".join(bytes((e.type_byte,)) + e.group.encode() + b"\0" + e.name.encode() + b"\0"
                           for e in entries)
        self.crc = zlib.crc32(content) & 0xFFFFFFFF
        self.items_served = 0  # item replies sent (a client with a TOC cache asks for none)

    def __len__(self) -> int:
        return len(self.entries)

    def answer(self, request: bytes, info_tail: bytes = b"") -> bytes | None:
        """The reply payload to a channel-0 TOC request, or None when there is nothing to say.

        ``info_tail`` is appended to the info reply (the log port adds its limits there).
        """
        if not request:
            return None
        command = request[0]
        if command == CMD_INFO_V2:
            return struct.pack("<BHI", CMD_INFO_V2, len(self.entries), self.crc) + info_tail
        if command == CMD_ITEM_V2 and len(request) >= 3:
            ident = struct.unpack_from("<H", request, 1)[0]
            if ident < len(self.entries):
                self.items_served += 1
                return self.entries[ident].item_payload()
            # The firmware answers an unknown id with the bare command and id (no type, no names).
            return struct.pack("<BH", CMD_ITEM_V2, ident)
        return None
