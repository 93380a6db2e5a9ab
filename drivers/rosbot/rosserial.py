"""rosserial (protocol rev 1, ``FF FE`` sync) framing: frame builder and a resynchronising parser.

Pure functions over bytes, so they are tested against the documented frames and shared by the
ROSbot driver and the firmware emulator. Frame: ``FF FE | len u16le | len-chk | topic u16le |
payload | chk`` with both checksums ``255 - sum % 256``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

SYNC = 0xFF
PROTOCOL_REV1 = 0xFE

# Reserved topic ids (rosserial_msgs/TopicInfo).
ID_PUBLISHER = 0
ID_SUBSCRIBER = 1
ID_SERVICE_SERVER_PUBLISHER = 2
ID_SERVICE_SERVER_SUBSCRIBER = 3
ID_PARAMETER_REQUEST = 6
ID_LOG = 7
ID_TIME = 10
ID_TX_STOP = 11

# The ROSbot firmware's buffers are 512 bytes; anything claiming far more is garbage.
MAX_PAYLOAD = 1024


def checksum(data: bytes) -> int:
    """rosserial's checksum: ``255 - sum(data) % 256``."""
    return 255 - (sum(data) & 0xFF)


def encode_frame(topic_id: int, payload: bytes = b"") -> bytes:
    """One complete frame for ``topic_id`` carrying ``payload``."""
    length = struct.pack("<H", len(payload))
    body = struct.pack("<H", topic_id) + payload
    return (
        bytes((SYNC, PROTOCOL_REV1)) + length + bytes((checksum(length),)) + body + bytes((checksum(body),))
    )


REQUEST_TOPICS = encode_frame(ID_PUBLISHER)
TX_STOP = encode_frame(ID_TX_STOP)


@dataclass
class FrameParser:
    """Feed bytes, get ``(topic_id, payload)`` frames; garbage and bad frames are skipped and counted."""

    frames: int = 0
    garbage_bytes: int = 0
    bad_frames: int = 0

    def __post_init__(self) -> None:
        self._buf = bytearray()

    def feed(self, data: bytes) -> list[tuple[int, bytes]]:
        """All complete frames in what arrived so far; a partial frame waits for more bytes."""
        buf = self._buf
        buf += data
        out: list[tuple[int, bytes]] = []
        pos = 0
        n = len(buf)
        while True:
            start = buf.find(b"\xff", pos)
            if start < 0:
                self.garbage_bytes += n - pos
                pos = n
                break
            self.garbage_bytes += start - pos
            pos = start
            if n - pos < 2:
                break
            if buf[pos + 1] != PROTOCOL_REV1:
                self.garbage_bytes += 1
                pos += 1
                continue
            if n - pos < 5:
                break
            lo, hi, lchk = buf[pos + 2], buf[pos + 3], buf[pos + 4]
            length = lo | hi << 8
            if (lo + hi + lchk) & 0xFF != 0xFF or length > MAX_PAYLOAD:
                self.bad_frames += 1
                self.garbage_bytes += 1
                pos += 1
                continue
            end = pos + 8 + length
            if n < end:
                break
            body = bytes(buf[pos + 5 : end - 1])
            if (sum(body) + buf[end - 1]) & 0xFF != 0xFF:
                self.bad_frames += 1
                self.garbage_bytes += 1
                pos += 1
                continue
            out.append((body[0] | body[1] << 8, body[2:]))
            self.frames += 1
            pos = end
        del buf[:pos]
        return out
