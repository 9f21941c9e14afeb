"""Structural check of an MCAP file: walk it record by record, find the first damaged one.

:func:`locate_damage` checks record framing at top level and inside chunks (plain or zstd),
that messages are on declared channels, that the summary's offsets point at records and that
the file ends with a footer and the closing magic, without trusting any length field enough
to allocate it (a zstd chunk decompresses to at most ``MAX_CHUNK_BYTES``). It needs neither
ROS nor rosbags; :mod:`launch_scripts.bag_reader` runs it before reading a bag.
"""

from __future__ import annotations

import mmap
import struct
import sys
from pathlib import Path
from typing import Any, NamedTuple

__all__ = ["MAX_CHUNK_BYTES", "Damage", "locate_damage"]

_MAGIC = b"\x89MCAP0\r\n"
# MCAP opcodes (https://mcap.dev/spec): 0x01 header ... 0x0F data end; 0x80-0xFF user records.
_OP_HEADER, _OP_FOOTER, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 0x01, 0x02, 0x04, 0x05, 0x06
_OP_NAMES = {
    0x01: "header", 0x02: "footer", 0x03: "schema", 0x04: "channel", 0x05: "message",
    0x06: "chunk", 0x07: "message index", 0x08: "chunk index", 0x09: "attachment",
    0x0A: "attachment index", 0x0B: "statistics", 0x0C: "metadata", 0x0D: "metadata index",
    0x0E: "summary offset", 0x0F: "data end",
}


class Damage(NamedTuple):
    """Where an MCAP file stops being readable."""

    offset: int
    """Byte offset of the first bad record."""
    messages_before: int
    """Complete message records before it."""
    reason: str
    """What is wrong there."""


MAX_CHUNK_BYTES = 256 * 2**20
"""Largest decompressed MCAP chunk the structural check accepts (a zstd bomb of a few kB
could otherwise decompress to gigabytes)."""


def _zstd_decompress(data: bytes, size: int) -> bytes:
    """Decompress a chunk to at most its declared ``size`` bytes (more is damage)."""
    if sys.version_info >= (3, 14):  # pragma: no cover
        from compression import zstd
    else:
        from backports import zstd
    if size > MAX_CHUNK_BYTES:
        raise ValueError(f"declares {size} uncompressed bytes (at most {MAX_CHUNK_BYTES})")
    out = zstd.ZstdDecompressor().decompress(data, max_length=size + 1)
    if len(out) != size:
        raise ValueError(f"decompresses to {len(out)} bytes{'+' if len(out) > size else ''}, "
                         f"its header declares {size}")
    return out


def locate_damage(mcap_path: str | Path) -> Damage | None:
    """Walk an MCAP file record by record and report the first damaged or missing record.

    Checks record framing at top level and inside chunks (lengths within bounds, known
    opcodes, message records long enough and on a declared channel) and that the file ends
    with a footer and the closing magic.

    Returns:
        None if the file is structurally sound, else where and why it is not.
    """
    path = Path(mcap_path)
    with path.open("rb") as f:
        size = path.stat().st_size
        if size == 0:
            return Damage(0, 0, "the file is empty")
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
            return _walk(data, size)


def _walk(data: Any, size: int) -> Damage | None:
    """:func:`locate_damage` on a buffer (bytes or mmap) of ``size`` bytes."""
    if data[:8] != _MAGIC:
        return Damage(0, 0, "the file does not start with the MCAP magic")
    pos, messages = 8, 0
    channels: set[int] = set()
    starts: dict[int, int] = {}  # top-level record offset -> opcode
    chunk_refs: list[int] = []  # chunk offsets named by chunk index records

    def walk_records(buf: bytes, start: int, end: int, base: int) -> Damage | None:
        """Check the records of one chunk; ``base`` maps buffer positions to file offsets."""
        nonlocal messages
        p = start
        while p < end:
            if p + 9 > end:
                return Damage(base + p, messages, "a record header is cut off")
            op, length = buf[p], struct.unpack_from("<Q", buf, p + 1)[0]
            if op == _OP_CHANNEL and p + 11 <= end:
                channels.add(struct.unpack_from("<H", buf, p + 9)[0])
            if op == _OP_MESSAGE:
                if length < 22 or p + 9 + length > end:
                    return Damage(base + p, messages,
                                  f"message record of length {length} does not fit its chunk")
                if struct.unpack_from("<H", buf, p + 9)[0] not in channels:
                    return Damage(base + p, messages, "message on an undeclared channel")
                messages += 1
            elif op not in (0x03, 0x04) or p + 9 + length > end:
                return Damage(base + p, messages,
                              f"unexpected record (opcode 0x{op:02x}, length {length}) in chunk")
            p += 9 + length
        return None

    while True:
        if pos + 9 > size:
            return Damage(pos, messages, "the file ends without a footer (truncated: the "
                          "recorder did not close the bag)")
        op, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        name = _OP_NAMES.get(op)
        if name is None and op < 0x80:
            return Damage(pos, messages, f"unknown record opcode 0x{op:02x}")
        end = pos + 9 + length
        if end > size:
            return Damage(pos, messages, f"{name or 'user'} record of {length} bytes runs past "
                          f"the end of the file ({size} bytes): truncated")
        if op == _OP_CHANNEL and length >= 2:
            channels.add(struct.unpack_from("<H", data, pos + 9)[0])
        elif op == _OP_MESSAGE:
            if length < 22:
                return Damage(pos, messages, f"message record of length {length} < 22")
            messages += 1
        elif op == _OP_CHUNK:
            body = pos + 9
            if length < 40:
                return Damage(pos, messages, f"chunk record of length {length} < 40")
            (clen,) = struct.unpack_from("<I", data, body + 28)
            cname = data[body + 32: body + 32 + clen].decode("utf-8", "replace")
            rstart = body + 32 + clen + 8
            if rstart > end:
                return Damage(pos, messages, "chunk header runs past the chunk record")
            (rlen,) = struct.unpack_from("<Q", data, rstart - 8)
            if rstart + rlen > end:
                return Damage(pos, messages, "chunk records run past the chunk record")
            raw = data[rstart: rstart + rlen]
            if cname == "zstd":
                try:
                    raw = _zstd_decompress(raw, struct.unpack_from("<Q", data, body + 16)[0])
                except Exception as err:  # noqa: BLE001 - any decoder failure is damage
                    return Damage(pos, messages, f"zstd chunk does not decompress: {err}")
                damage = walk_records(raw, 0, len(raw), 0)
                if damage is not None:  # offsets inside a compressed chunk: report the chunk
                    damage = damage._replace(offset=pos, reason=f"in the chunk: {damage.reason}")
            elif cname == "":
                damage = walk_records(data, rstart, rstart + rlen, 0)
            else:
                return Damage(pos, messages, f"unsupported chunk compression {cname!r}")
            if damage is not None:
                return damage
        elif op == 0x08 and length >= 24:  # chunk index: chunk_start_offset at byte 16
            chunk_refs.append(struct.unpack_from("<Q", data, pos + 9 + 16)[0])
        elif op == _OP_FOOTER:
            if data[end:end + 8] != _MAGIC:
                return Damage(end, messages, "the footer is not followed by the closing magic")
            # Readers follow these offsets; each must be 0 (none) or a record seen above.
            refs = ([("summary", o) for o in struct.unpack_from("<QQ", data, pos + 9)]
                    if length >= 16 else [])
            refs += [("chunk", o) for o in chunk_refs]
            for what, off in refs:
                if off and (off not in starts or (what == "chunk" and starts[off] != _OP_CHUNK)):
                    return Damage(pos, messages, f"the {what} offset {off} in the summary does "
                                  "not point at a record")
            return None
        starts[pos] = op
        pos = end
