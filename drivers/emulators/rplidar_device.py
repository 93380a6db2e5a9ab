"""An RPLiDAR A1/A2/A3 over a pty: info, health, conf, standard scan, express (legacy and dense).

Independent encoders for the byte formats (the driver has the decoders), fed by a ``RangeSource``
(default: a synthetic room). Sample ``n`` of the stream lies at ``n * 360 / samples_per_rev`` degrees
(clockwise, as the device counts), so a driver binning into as many beams sees one sample per beam.
Faults for tests: random garbage and dropouts, ``inject()``, ``reset_now()`` (the boot banner, then
idle) and ``protection_stop()`` (health Error until a RESET).
"""

from __future__ import annotations

import random
import struct
from functools import reduce
from operator import xor
from pathlib import Path

import numpy as np

from drivers.emulators.pty_device import PtyDevice
from drivers.emulators.sources import RangeSource, SyntheticRoom
from drivers.rplidar import protocol as rp

MODELS: dict[str, dict] = {
    "a1": {"model": 0x18, "firmware": (1, 29), "hardware": 7, "scan_hz": 5.5},
    "a2": {"model": 0x28, "firmware": (1, 27), "hardware": 5, "scan_hz": 10.0},
    "a3": {"model": 0x31, "firmware": (1, 26), "hardware": 6, "scan_hz": 10.0},
}
# Scan modes the emulator reports through GET_LIDAR_CONF: (name, answer type).
SCAN_MODES = (
    ("Standard", rp.TYPE_MEASUREMENT),
    ("Express", rp.TYPE_CAPSULE),
    ("Boost", rp.TYPE_DENSE_CAPSULE),
)


def banner(model: str) -> bytes:
    """The ASCII text a real unit prints after RESET (undocumented; the length varies by firmware)."""
    m = MODELS[model]
    return (f"RP LIDAR System.\r\nFirmware Ver {m['firmware'][0]}.{m['firmware'][1]:02d} - rc0, "
            f"HW Ver {m['hardware']}\r\nModel: {m['model']:02X}\r\n").encode()  # fmt: skip


def descriptor(length: int, multiple: bool, dtype: int) -> bytes:
    """``A5 5A`` + u32 (length | mode << 30) + type."""
    return b"\xa5\x5a" + struct.pack("<I", length | (int(multiple) << 30)) + bytes((dtype,))


def encode_standard(
    angle_deg: np.ndarray, dist_mm: np.ndarray, quality: np.ndarray, start: np.ndarray
) -> bytes:
    """5-byte SCAN samples: S/!S/quality, check bit + angle q6, distance q2."""
    angle_q6 = np.rint(np.asarray(angle_deg) * 64).astype(np.int64) % (360 * 64)
    dist_q2 = np.clip(np.rint(np.asarray(dist_mm) * 4), 0, 65535).astype(np.int64)
    s = np.asarray(start).astype(np.int64)
    out = np.empty((len(angle_q6), 5), np.uint8)
    out[:, 0] = (np.asarray(quality).astype(np.int64) << 2) | ((1 - s) << 1) | s
    word = (angle_q6 << 1) | 1
    out[:, 1], out[:, 2] = word & 0xFF, word >> 8
    out[:, 3], out[:, 4] = dist_q2 & 0xFF, dist_q2 >> 8
    return out.tobytes()


def _capsule(start_angle_deg: float, start_flag: bool, body: bytes) -> bytes:
    word = (round(start_angle_deg * 64) % (360 * 64)) | (0x8000 if start_flag else 0)
    rest = struct.pack("<H", word) + body
    chk = reduce(xor, rest, 0)
    return bytes((0xA0 | (chk & 0xF), 0x50 | (chk >> 4))) + rest


def encode_capsule(
    start_angle_deg: float, start_flag: bool, dist_mm: np.ndarray, dtheta_deg: np.ndarray
) -> bytes:
    """A legacy express capsule: 16 cabins of two 14-bit mm distances with 6-bit q3 angle offsets."""
    d = np.clip(np.rint(dist_mm), 0, 16383).astype(np.int64)
    q3 = np.clip(np.rint(np.asarray(dtheta_deg) * 8), 0, 63).astype(np.int64)
    body = bytearray()
    for c in range(16):
        d1, d2, o1, o2 = d[2 * c], d[2 * c + 1], q3[2 * c], q3[2 * c + 1]
        body += struct.pack(
            "<HHB", (d1 << 2) | (o1 >> 4), (d2 << 2) | (o2 >> 4), (o1 & 0xF) | ((o2 & 0xF) << 4)
        )
    return _capsule(start_angle_deg, start_flag, bytes(body))


def encode_dense_capsule(start_angle_deg: float, start_flag: bool, dist_mm: np.ndarray) -> bytes:
    """A dense capsule: 40 u16 mm distances."""
    d = np.clip(np.rint(dist_mm), 0, 65535).astype("<u2")
    return _capsule(start_angle_deg, start_flag, d.tobytes())


class ScanStream:
    """Sample and capsule bytes for a ``RangeSource``; sample ``n`` at ``n * 360 / samples_per_rev`` deg."""

    def __init__(self, source: RangeSource, samples_per_rev: int = 360, noise_mm: float = 0.0, seed: int = 0):
        self.source = source
        self.step = 360.0 / samples_per_rev
        self.spr = samples_per_rev
        self.noise_mm = noise_mm
        self.rng = np.random.default_rng(seed)

    def angles(self, n0: int, count: int) -> np.ndarray:
        """Device angles [deg, clockwise] of samples n0 .. n0+count-1."""
        return (np.arange(n0, n0 + count) % self.spr) * self.step

    def distances_mm(self, angle_deg: np.ndarray) -> np.ndarray:
        """Distances [mm] at device angles; 0 where the source sees nothing."""
        r = self.source.ranges(-np.radians(angle_deg)) * 1000.0
        if self.noise_mm:
            r = r + self.rng.normal(0.0, self.noise_mm, len(r))
        return np.where(np.isfinite(r) & (r > 0), r, 0.0)

    def standard(self, n0: int, count: int) -> bytes:
        """``count`` SCAN samples from sample ``n0``."""
        a = self.angles(n0, count)
        d = self.distances_mm(a)
        return encode_standard(a, d, np.where(d > 0, 47, 0), np.arange(n0, n0 + count) % self.spr == 0)

    def capsule(self, i: int, dense: bool, first: bool) -> bytes:
        """Capsule ``i`` (samples 32i.. or 40i..); legacy capsules carry a varying dθ compensation."""
        per = 40 if dense else 32
        a = self.angles(per * i, per)
        d = self.distances_mm(a)
        if dense:
            return encode_dense_capsule(a[0], first, d)
        offset = self._offset(i)
        w0 = round((a[0] + offset) * 64) / 64
        w1 = round((float(self.angles(per * (i + 1), 1)[0]) + self._offset(i + 1)) * 64) / 64
        diff = (w1 - w0) % 360.0
        nominal = w0 + diff * np.arange(per) / per
        dtheta = np.mod(nominal - a + 180.0, 360.0) - 180.0
        return encode_capsule(w0, first, d, dtheta)

    @staticmethod
    def _offset(i: int) -> float:
        return (i % 4) * 0.5  # degrees the capsule's start angle leads its first sample


class RPLidarEmulator(PtyDevice):
    """An RPLiDAR answering the real requests over a pty."""

    def __init__(
        self,
        source: RangeSource | None = None,
        *,
        model: str = "a2",
        samples_per_rev: int = 360,
        scan_hz: float | None = None,
        garbage: float = 0.0,
        dropout: float = 0.0,
        noise_mm: float = 0.0,
        link: str | Path | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__(link=link)
        if model not in MODELS:
            raise ValueError(f"model must be one of {', '.join(MODELS)}")
        self.model = model
        self.spec = MODELS[model]
        self.stream = ScanStream(source or SyntheticRoom(), samples_per_rev, noise_mm, seed)
        self.scan_hz = scan_hz or self.spec["scan_hz"]
        self.garbage, self.dropout = garbage, dropout
        self.rng = random.Random(seed)
        self.serial = bytes(self.rng.randrange(256) for _ in range(16))
        self.commands: list[tuple[int, bytes]] = []  # every request received: (cmd, payload)
        self.bad_requests = 0
        self.pwm = 0
        self.on_plug()

    @property
    def motor_spinning(self) -> bool:
        """A1: always (a pty has no DTR to stop it); A2/A3: while the PWM is above zero."""
        return self.model == "a1" or self.pwm > 0

    def on_plug(self) -> None:
        """Power-on: idle, health Good, motor off."""
        self._in = bytearray()
        self.scanning: str | None = None
        self.health = (0, 0)
        self.pwm = 0
        self._t0 = 0.0
        self._emitted = 0

    def inject(self, data: bytes) -> None:
        """Write raw bytes into the stream (garbage, truncated packets)."""
        self.write(data)

    def reset_now(self) -> None:
        """Reboot the core mid-stream as a RESET would: banner, then idle."""
        with self.lock:
            self.scanning = None
            self.health = (0, 0)
            self.write(banner(self.model))

    def protection_stop(self, code: int = 0x8002) -> None:
        """Enter the protection-stop state: scanning ends, health reads Error until RESET."""
        with self.lock:
            self.scanning = None
            self.health = (2, code)

    # --- requests ------------------------------------------------------------------------------

    def on_bytes(self, data: bytes, now: float) -> None:
        buf = self._in
        buf += data
        while True:
            i = buf.find(b"\xa5")
            if i < 0:
                buf.clear()
                return
            del buf[:i]
            if len(buf) < 2:
                return
            cmd = buf[1]
            if not cmd & 0x80:
                del buf[:2]
                self._handle(cmd, b"", now)
                continue
            if len(buf) < 3 or len(buf) < 4 + buf[2]:
                return
            size = buf[2]
            packet = bytes(buf[: 4 + size])
            del buf[: 4 + size]
            if reduce(xor, packet[:-1], 0) != packet[-1]:
                self.bad_requests += 1
                continue
            self._handle(cmd, packet[3:-1], now)

    def _handle(self, cmd: int, payload: bytes, now: float) -> None:
        self.commands.append((cmd, payload))
        if cmd == rp.CMD_SET_MOTOR_PWM:  # handled by the A2/A3 adapter board; streaming goes on
            if self.model != "a1" and len(payload) == 2:
                self.pwm = struct.unpack("<H", payload)[0]
            return
        self.scanning = None  # any other request ends a scan
        spec = self.spec
        if cmd == rp.CMD_RESET:
            self.health = (0, 0)
            self.write(banner(self.model))
        elif cmd == rp.CMD_GET_INFO:
            fw = spec["firmware"]
            body = bytes((spec["model"], fw[1], fw[0], spec["hardware"])) + self.serial
            self.write(descriptor(20, False, rp.TYPE_INFO) + body)
        elif cmd == rp.CMD_GET_HEALTH:
            self.write(descriptor(3, False, rp.TYPE_HEALTH) + struct.pack("<BH", *self.health))
        elif cmd == rp.CMD_GET_SAMPLERATE:
            us = round(1e6 / (self.stream.spr * self.scan_hz))
            self.write(descriptor(4, False, rp.TYPE_SAMPLERATE) + struct.pack("<HH", us, us))
        elif cmd == rp.CMD_GET_LIDAR_CONF and len(payload) >= 4:
            self._conf(payload)
        elif cmd in (rp.CMD_SCAN, rp.CMD_FORCE_SCAN) and self.health[0] != 2:
            self.write(descriptor(5, True, rp.TYPE_MEASUREMENT))
            self._begin("standard", now)
        elif cmd == rp.CMD_EXPRESS_SCAN and len(payload) == 5 and self.health[0] != 2:
            mode = payload[0]
            dense = mode < len(SCAN_MODES) and SCAN_MODES[mode][1] == rp.TYPE_DENSE_CAPSULE
            self.write(descriptor(84, True, rp.TYPE_DENSE_CAPSULE if dense else rp.TYPE_CAPSULE))
            self._begin("dense" if dense else "express", now)

    def _conf(self, payload: bytes) -> None:
        conf_type = struct.unpack_from("<I", payload)[0]
        mode = struct.unpack_from("<H", payload, 4)[0] if len(payload) >= 6 else 0
        if conf_type == rp.CONF_SCAN_MODE_COUNT:
            data = struct.pack("<H", len(SCAN_MODES))
        elif conf_type == rp.CONF_SCAN_MODE_ANS_TYPE and mode < len(SCAN_MODES):
            data = bytes((SCAN_MODES[mode][1],))
        elif conf_type == rp.CONF_SCAN_MODE_TYPICAL:
            data = struct.pack("<H", 1)
        elif conf_type == rp.CONF_SCAN_MODE_NAME and mode < len(SCAN_MODES):
            data = SCAN_MODES[mode][0].encode() + b"\0"
        else:
            data = b""
        body = struct.pack("<I", conf_type) + data
        self.write(descriptor(len(body), False, rp.TYPE_CONF) + body)

    def _begin(self, kind: str, now: float) -> None:
        self.scanning, self._t0, self._emitted, self._first = kind, now, 0, True

    # --- streaming -----------------------------------------------------------------------------

    def tick(self, now: float) -> None:
        if self.scanning is None:
            return
        per = {"standard": 1, "express": 32, "dense": 40}[self.scanning]
        if not self.motor_spinning:  # no samples, and no backlog when the motor starts
            self._t0 = now - self._emitted * per / self._rate()
            return
        due = int((now - self._t0) * self._rate() / per) - self._emitted
        due = min(due, max(1, self.stream.spr // per))  # never more than a turn at once
        if due <= 0:
            return
        if self.scanning == "standard":
            chunk = self.stream.standard(self._emitted, due)
        else:
            dense = self.scanning == "dense"
            parts = [
                self.stream.capsule(self._emitted + k, dense, self._first and k == 0) for k in range(due)
            ]
            chunk = b"".join(parts)
            self._first = False
        self._emitted += due
        self.write(self._corrupt(chunk))

    def _rate(self) -> float:
        return self.stream.spr * self.scan_hz

    def _corrupt(self, chunk: bytes) -> bytes:
        if self.garbage and self.rng.random() < self.garbage:
            at = self.rng.randrange(len(chunk) + 1)
            junk = bytes(self.rng.randrange(256) for _ in range(self.rng.randint(1, 40)))
            chunk = chunk[:at] + junk + chunk[at:]
        if self.dropout and self.rng.random() < self.dropout and len(chunk) > 1:
            at = self.rng.randrange(len(chunk))
            chunk = chunk[:at] + chunk[at + self.rng.randint(1, 40) :]
        return chunk


def standard_scan_bytes(source: RangeSource, samples: int, samples_per_rev: int = 360) -> bytes:
    """A SCAN stream of ``samples`` samples (without the descriptor), for benchmarks."""
    return ScanStream(source, samples_per_rev).standard(0, samples)


def express_scan_bytes(
    source: RangeSource, capsules: int, samples_per_rev: int = 360, dense: bool = False
) -> bytes:
    """An EXPRESS stream of ``capsules`` capsules (without the descriptor), for benchmarks."""
    stream = ScanStream(source, samples_per_rev)
    return b"".join(stream.capsule(i, dense, i == 0) for i in range(capsules))
