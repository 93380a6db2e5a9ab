"""micro-ROS serial framing (XRCE "stream framing"): frame builder, CRC-16/ARC and a resynchronising parser.

Frame: ``7E | src | dst | len u16le | payload | crc u16le``; every byte after the flag is escaped
(``7E -> 7D 5E``, ``7D -> 7D 5D``), the CRC is CRC-16/ARC over the unescaped payload. There is no end
flag: a ``7E`` always starts a new frame, so a truncated frame is dropped at the next flag.
Pure functions over bytes, shared by the micro-ROS agent, the probe and (checked against the
documented byte examples in the tests) the firmware emulator.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

FLAG = 0x7E
ESCAPE = 0x7D
XOR = 0x20
MAX_PAYLOAD = 512  # the firmware's transport MTU (UXR_CONFIG_CUSTOM_TRANSPORT_MTU)


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_TABLE = _crc_table()


def crc16_arc(data: bytes) -> int:
    """CRC-16/ARC (poly 0x8005 reflected, init 0): the framing's checksum."""
    crc = 0
    for byte in data:
        crc = (crc >> 8) ^ _TABLE[(crc ^ byte) & 0xFF]
    return crc


def escape(data: bytes) -> bytes:
    """``data`` with the flag and escape bytes escaped."""
    return data.replace(b"\x7d", b"\x7d\x5d").replace(b"\x7e", b"\x7d\x5e")


def unescape(data: bytes) -> bytes:
    """Undo ``escape``: the byte after each ``7D`` is XORed with 0x20."""
    if b"\x7d" not in data:
        return data
    parts = data.split(b"\x7d")
    out = bytearray(parts[0])
    for part in parts[1:]:
        if part:
            out.append(part[0] ^ XOR)
            out += part[1:]
    return bytes(out)


def encode_frame(payload: bytes, src: int = 0, dst: int = 0) -> bytes:
    """One frame carrying ``payload`` from address ``src`` to ``dst`` (micro-ROS uses 0 both ways)."""
    body = (
        bytes((src, dst)) + struct.pack("<H", len(payload)) + payload + struct.pack("<H", crc16_arc(payload))
    )
    return bytes((FLAG,)) + escape(body)


@dataclass
class FrameParser:
    """Feed bytes, get ``(src, dst, payload)`` frames; garbage, truncated and bad-CRC frames are counted."""

    max_payload: int = MAX_PAYLOAD
    frames: int = 0
    garbage_bytes: int = 0
    bad_frames: int = 0  # CRC errors, impossible lengths, frames cut short by the next flag

    def __post_init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[tuple[int, int, bytes]]:
        """Every complete frame in what arrived so far; a partial frame waits for more bytes."""
        buf = self._buf
        buf += data
        out: list[tuple[int, int, bytes]] = []
        while buf:
            start = buf.find(b"\x7e")
            if start < 0:
                self.garbage_bytes += len(buf)
                buf.clear()
                break
            if start:
                self.garbage_bytes += start
                del buf[:start]
            nxt = buf.find(b"\x7e", 1)
            raw = bytes(buf[1:] if nxt < 0 else buf[1:nxt])
            if nxt < 0 and raw.endswith(b"\x7d"):
                raw = raw[:-1]  # an escape split across reads: its byte is still to come
            body = unescape(raw)
            if len(body) >= 4:
                length = body[2] | body[3] << 8
                if length > self.max_payload:
                    self.bad_frames += 1
                    del buf[: 1 if nxt < 0 else nxt]
                    continue
                if len(body) >= length + 6:
                    payload = body[4 : 4 + length]
                    if crc16_arc(payload) == (body[4 + length] | body[5 + length] << 8):
                        out.append((body[0], body[1], payload))
                        self.frames += 1
                        used = len(escape(body[: length + 6]))
                        self.garbage_bytes += len(raw) - used
                    else:
                        self.bad_frames += 1
                    del buf[: len(buf) if nxt < 0 else nxt]
                    continue
            if nxt < 0:
                break  # wait for the rest
            self.bad_frames += 1  # cut short by the next flag
            del buf[:nxt]
        return out
