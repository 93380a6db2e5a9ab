"""RPLiDAR (A1/A2/A3) wire protocol: requests, response descriptors, and stream decoders.

Pure functions and classes over bytes so they can be tested and benchmarked without a port. The
decoders resynchronise on garbage: the standard decoder slides byte by byte until ``lock`` samples
in a row pass the check bits, the capsule decoder until sync nibbles and XOR checksum match; every
skipped byte is counted. Angles are degrees clockwise as the device reports them.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import reduce
from operator import xor

import numpy as np

SYNC = 0xA5
SYNC2 = 0x5A

CMD_STOP = 0x25
CMD_RESET = 0x40
CMD_SCAN = 0x20
CMD_FORCE_SCAN = 0x21
CMD_EXPRESS_SCAN = 0x82
CMD_GET_INFO = 0x50
CMD_GET_HEALTH = 0x52
CMD_GET_SAMPLERATE = 0x59
CMD_GET_LIDAR_CONF = 0x84
CMD_SET_MOTOR_PWM = 0xF0

TYPE_INFO = 0x04
TYPE_HEALTH = 0x06
TYPE_SAMPLERATE = 0x15
TYPE_CONF = 0x20
TYPE_MEASUREMENT = 0x81
TYPE_CAPSULE = 0x82
TYPE_DENSE_CAPSULE = 0x85

CONF_SCAN_MODE_COUNT = 0x70
CONF_SCAN_MODE_ANS_TYPE = 0x75
CONF_SCAN_MODE_TYPICAL = 0x7C
CONF_SCAN_MODE_NAME = 0x7F

HEALTH_STATUS = {0: "Good", 1: "Warning", 2: "Error"}
CAPSULE_SIZE = 84


def request(cmd: int, payload: bytes = b"") -> bytes:
    """A request packet: ``A5 cmd`` or ``A5 cmd size payload checksum`` (XOR of all before it)."""
    if not payload and not cmd & 0x80:
        return bytes((SYNC, cmd))
    head = bytes((SYNC, cmd, len(payload))) + payload
    return head + bytes((reduce(xor, head, 0),))


def express_request(working_mode: int = 0) -> bytes:
    """EXPRESS_SCAN with a working mode (0 = legacy capsules; a scan-mode id on newer firmware)."""
    return request(CMD_EXPRESS_SCAN, struct.pack("<BHH", working_mode, 0, 0))


def pwm_request(pwm: int) -> bytes:
    """SET_MOTOR_PWM (A2/A3 USB adapter): 0 stops the motor, 1023 is full speed."""
    return request(CMD_SET_MOTOR_PWM, struct.pack("<H", max(0, min(1023, pwm))))


def conf_request(conf_type: int, mode: int | None = None) -> bytes:
    """GET_LIDAR_CONF for ``conf_type``, per scan mode when ``mode`` is given."""
    payload = struct.pack("<I", conf_type) + (struct.pack("<H", mode) if mode is not None else b"")
    return request(CMD_GET_LIDAR_CONF, payload)


@dataclass(frozen=True)
class Descriptor:
    """A response descriptor: payload length per response, single or multiple responses, data type."""

    length: int
    multiple: bool
    dtype: int


def find_descriptor(buf: bytes | bytearray, dtype: int) -> tuple[Descriptor, int] | None:
    """The first descriptor of type ``dtype`` in ``buf`` and the offset just after it; None if absent yet."""
    pos = 0
    while True:
        i = buf.find(b"\xa5\x5a", pos)
        if i < 0 or i + 7 > len(buf):
            return None
        word = struct.unpack_from("<I", buf, i + 2)[0]
        if buf[i + 6] == dtype:
            return Descriptor(word & 0x3FFFFFFF, word >> 30 == 1, dtype), i + 7
        pos = i + 1


@dataclass(frozen=True)
class DeviceInfo:
    """GET_INFO: model byte, firmware, hardware version and serial number."""

    model: int
    firmware: tuple[int, int]
    hardware: int
    serial: str

    @property
    def model_name(self) -> str:
        """ "A2M8" for model 0x28."""
        return f"A{self.model >> 4}M{self.model & 0xF}"

    @property
    def firmware_version(self) -> str:
        """ "1.29" style."""
        return f"{self.firmware[0]}.{self.firmware[1]:02d}"


def parse_info(data: bytes) -> DeviceInfo:
    """The 20-byte GET_INFO payload (serial printed byte 0 first, as the SDK tools do)."""
    if len(data) < 20:
        raise ValueError(f"GET_INFO payload is 20 bytes, got {len(data)}")
    return DeviceInfo(data[0], (data[2], data[1]), data[3], data[4:20].hex().upper())


def parse_health(data: bytes) -> tuple[str, int]:
    """GET_HEALTH: (status name, error code); the code is little-endian."""
    if len(data) < 3:
        raise ValueError(f"GET_HEALTH payload is 3 bytes, got {len(data)}")
    return HEALTH_STATUS.get(data[0], f"Unknown({data[0]})"), data[1] | data[2] << 8


@dataclass
class Samples:
    """Decoded samples: angle [deg, clockwise], distance [mm, 0 = invalid], quality, start-of-revolution."""

    angle: np.ndarray
    distance: np.ndarray
    quality: np.ndarray
    start: np.ndarray

    @classmethod
    def empty(cls) -> Samples:
        """No samples."""
        z = np.zeros(0)
        return cls(z, z, z, np.zeros(0, bool))

    def __len__(self) -> int:
        return len(self.angle)


class StandardDecoder:
    """SCAN / FORCE_SCAN samples (5 bytes, type 0x81) from a byte stream, with resync on garbage."""

    def __init__(self, lock: int = 8, max_step: float = 30.0) -> None:
        self.lock = lock
        self.max_step = max_step
        self.implausible = 0
        self._tail = np.full(2, np.nan)  # the last two angles, for the plausibility check
        self._last = 360.0  # so the first S sample starts a turn
        self.samples = 0
        self.skipped_bytes = 0
        self.resyncs = 0
        self._buf = b""
        self._locked = False

    @staticmethod
    def _valid(b: np.ndarray) -> np.ndarray:
        """Per 5-byte row: S == !S inverted, check bit set, angle below 360 degrees."""
        angle_q6 = (b[:, 1].astype(np.uint16) | b[:, 2].astype(np.uint16) << 8) >> 1
        return (((b[:, 0] ^ (b[:, 0] >> 1)) & 1) == 1) & ((b[:, 1] & 1) == 1) & (angle_q6 < 360 * 64)

    def feed(self, data: bytes) -> Samples:
        """The samples completed by ``data``."""
        buf = self._buf = bytes(self._buf) + data  # immutable: numpy views may outlive this call
        out: list[np.ndarray] = []
        pos = 0
        while True:
            if not self._locked:
                start = self._hunt(pos)
                if start < 0:  # keep the tail: a valid run may begin there
                    keep = max(pos, len(buf) - 5 * self.lock - 4)
                    self.skipped_bytes += keep - pos
                    pos = keep
                    break
                self.skipped_bytes += start - pos
                pos, self._locked = start, True
            n = (len(buf) - pos) // 5
            if n == 0:
                break
            rows = np.frombuffer(buf, np.uint8, n * 5, pos).reshape(n, 5)
            ok = self._valid(rows)
            bad = np.flatnonzero(~ok)
            good = n if len(bad) == 0 else int(bad[0])
            if good:
                out.append(rows[:good].copy())
            pos += good * 5
            if good < n:
                self._locked = False
                self.resyncs += 1
            else:
                break
        self._buf = buf[pos:]
        if not out:
            return Samples.empty()
        rows = np.concatenate(out)
        angle = ((rows[:, 1].astype(np.uint16) | rows[:, 2].astype(np.uint16) << 8) >> 1) / 64.0
        keep = self._plausible(angle)
        self.implausible += int(len(keep) - keep.sum())
        rows, angle = rows[keep], angle[keep]
        self.samples += len(rows)
        before = np.concatenate(([self._last], angle[:-1]))
        self._last = float(angle[-1]) if len(angle) else self._last
        return Samples(
            angle,
            (rows[:, 3].astype(np.uint16) | rows[:, 4].astype(np.uint16) << 8) / 4.0,
            (rows[:, 0] >> 2).astype(np.float64),
            (rows[:, 0] & 1).astype(bool) & (angle < before),  # a new turn starts where the angle wraps
        )

    def _plausible(self, angle: np.ndarray) -> np.ndarray:
        """Samples whose angle follows one of the two before by less than ``max_step`` degrees.

        Two check bits per sample let a misaligned read through now and then; its angle is random,
        so it is dropped here before its S bit can cut a revolution short.
        """
        prev = np.concatenate((self._tail, angle))
        n = len(angle)
        d1 = (angle - prev[1 : n + 1]) % 360.0
        d2 = (angle - prev[:n]) % 360.0
        self._tail = prev[-2:]
        return ~((d1 >= self.max_step) & (d2 >= self.max_step))  # nan (no history yet) passes

    def _hunt(self, pos: int) -> int:
        """The first offset from ``pos`` where ``lock`` valid samples follow in a row, or -1."""
        buf = self._buf
        span = len(buf) - pos - 5 * self.lock
        if span < 0:
            return -1
        b = np.frombuffer(buf, np.uint8, len(buf) - pos, pos)
        m = len(b) - 4
        b0, b1, b2 = b[:m], b[1 : m + 1], b[2 : m + 2]
        angle_q6 = (b1.astype(np.uint16) | b2.astype(np.uint16) << 8) >> 1
        v = (((b0 ^ (b0 >> 1)) & 1) == 1) & ((b1 & 1) == 1) & (angle_q6 < 360 * 64)
        run = v[: span + 1].copy()
        for k in range(1, self.lock):
            run &= v[5 * k : 5 * k + span + 1]
        hits = np.flatnonzero(run)
        if len(hits) == 0:
            return -1
        return pos + int(hits[0])


class CapsuleDecoder:
    """EXPRESS_SCAN capsules, legacy (0x82, 32 samples with dθ) or dense (0x85, 40 samples), 84 bytes.

    The samples of a capsule are placed with the next capsule's start angle, so output lags one
    capsule; a capsule with the S bit, or one after skipped bytes, starts over (SDK behaviour).
    Angle compensation follows the SDK: the 6-bit q3 dθ is unsigned and subtracted.
    """

    def __init__(self, dense: bool = False) -> None:
        self.dense = dense
        self.samples = 0
        self.skipped_bytes = 0
        self.bad_checksums = 0
        self.capsules = 0
        self._buf = b""
        self._prev: np.ndarray | None = None
        self._prev_angle_q6 = 0
        self._last_angle = 0.0

    def feed(self, data: bytes) -> Samples:
        """The samples completed by ``data``; whole runs of good capsules are decoded at once."""
        buf = self._buf = self._buf + data
        out: list[Samples] = []
        pos = 0
        while len(buf) - pos >= CAPSULE_SIZE:
            n = (len(buf) - pos) // CAPSULE_SIZE
            caps = np.frombuffer(buf, np.uint8, n * CAPSULE_SIZE, pos).reshape(n, CAPSULE_SIZE)
            synced = ((caps[:, 0] >> 4) == 0xA) & ((caps[:, 1] >> 4) == 0x5)
            chk = (caps[:, 0] & 0xF) | ((caps[:, 1] & 0xF) << 4)
            ok = synced & (np.bitwise_xor.reduce(caps[:, 2:], axis=1) == chk)
            good = n if ok.all() else int(np.argmin(ok))
            if good:
                self._decode(caps[:good], out)
                pos += good * CAPSULE_SIZE
                continue
            self.bad_checksums += bool(synced[0])
            nxt = self._next_candidate(pos + 1)
            self.skipped_bytes += nxt - pos
            self._prev = None  # angles need two good capsules in a row
            pos = nxt
        self._buf = buf[pos:]
        if not out:
            return Samples.empty()
        return Samples(
            *(np.concatenate([getattr(s, f) for s in out]) for f in ("angle", "distance", "quality", "start"))
        )

    def _next_candidate(self, pos: int) -> int:
        """The next offset whose two bytes carry the sync nibbles A and 5 (or the last byte)."""
        buf = self._buf
        end = len(buf) - 1
        if pos >= end:
            return end
        b = np.frombuffer(buf, np.uint8, len(buf) - pos, pos)
        hits = np.flatnonzero(((b[:-1] >> 4) == 0xA) & ((b[1:] >> 4) == 0x5))
        return pos + int(hits[0]) if len(hits) else end

    def _decode(self, caps: np.ndarray, out: list[Samples]) -> None:
        self.capsules += len(caps)
        word = caps[:, 2].astype(np.int64) | caps[:, 3].astype(np.int64) << 8
        q6, restart = word & 0x7FFF, (word >> 15).astype(bool)
        if self._prev is not None:
            caps = np.concatenate((self._prev[None, :], caps))
            q6 = np.concatenate(([self._prev_angle_q6], q6))
            restart = np.concatenate(([False], restart))
        self._prev, self._prev_angle_q6 = caps[-1].copy(), int(q6[-1])
        pair = ~restart[1:]  # capsule k is placed with capsule k+1's start angle, unless k+1 restarts
        if not pair.any():
            return
        a, qa, qb = caps[:-1][pair], q6[:-1][pair], q6[1:][pair]
        diff = qb - qa + np.where(qa > qb, 360 * 64, 0)
        m = len(a)
        if self.dense:
            per = 40
            dist = np.ascontiguousarray(a[:, 4:84]).view("<u2").reshape(m, per).astype(np.float64)
            dtheta = 0.0
        else:
            per = 32
            cab = a[:, 4:84].reshape(m, 16, 5).astype(np.int64)
            d1, d2, o = cab[:, :, 0] | cab[:, :, 1] << 8, cab[:, :, 2] | cab[:, :, 3] << 8, cab[:, :, 4]
            dist = np.stack((d1 >> 2, d2 >> 2), axis=2).reshape(m, per).astype(np.float64)
            dtheta = (
                np.stack(((o & 0xF) | (d1 & 0x3) << 4, (o >> 4) | (d2 & 0x3) << 4), axis=2).reshape(m, per)
                / 8.0
            )
        k = np.arange(per)
        angle = np.mod(qa[:, None] / 64.0 + diff[:, None] / 64.0 * k / per - dtheta, 360.0).reshape(-1)
        dist = dist.reshape(-1)
        start = np.diff(np.concatenate(([self._last_angle], angle))) < -180.0
        self._last_angle = float(angle[-1])
        self.samples += len(angle)
        out.append(Samples(angle, dist, np.where(dist > 0, 47.0, 0.0), start))
