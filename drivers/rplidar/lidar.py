"""The RPLiDAR A1/A2/A3 driver: a reader thread that keeps the device scanning and the latest turn.

Start-up (and every restart): stop and flush, GET_INFO, GET_HEALTH (RESET on a protection stop),
motor on (DTR low on A1, SET_MOTOR_PWM on A2/A3), then SCAN or EXPRESS_SCAN (legacy or dense
capsules). It restarts the scan when no valid sample came for ``timeout`` s (a reset mid-stream, a
stalled motor); once the port is gone (an unplug) ``read()`` raises ``DeviceLost`` and the driver
node's supervisor opens it anew. A port without modem control (a pty) is fine.
"""

from __future__ import annotations

import logging
import math
import struct
import threading
import time
from typing import Any

from drivers.newest import Newest
from drivers.rplidar.protocol import (
    CMD_GET_HEALTH,
    CMD_GET_INFO,
    CMD_RESET,
    CMD_SCAN,
    CMD_STOP,
    CONF_SCAN_MODE_ANS_TYPE,
    CONF_SCAN_MODE_COUNT,
    TYPE_CAPSULE,
    TYPE_CONF,
    TYPE_DENSE_CAPSULE,
    TYPE_HEALTH,
    TYPE_INFO,
    TYPE_MEASUREMENT,
    CapsuleDecoder,
    DeviceInfo,
    StandardDecoder,
    conf_request,
    express_request,
    find_descriptor,
    parse_health,
    parse_info,
    pwm_request,
    request,
)
from drivers.rplidar.scan import ScanAssembler
from drivers.serial_link import SerialLink
from lira_hw.config import Config, choices, default
from lira_hw.errors import DeviceLost, DeviceTimeout, ProtocolError
from lira_hw.interfaces import Clock, Lidar, Scan, wall_clock
from lira_hw.timing import Backoff, Deadline

log = logging.getLogger(__name__)

# Between reads of the scan stream [s]: lets a batch of samples gather, so the reader wakes some
# 100 times a second rather than for every few bytes a USB adapter hands over (a turn takes 100 ms).
STREAM_BATCH = 0.01


class RPLidar(Lidar):
    """A Slamtec RPLiDAR A1, A2 or A3 on a serial port (115200 baud for A1/A2M8, 256000 for A2M12/A3)."""

    def __init__(
        self,
        port: str = default("lidar.port"),
        baudrate: int = default("lidar.baudrate"),
        *,
        model: str = default("lidar.model"),
        mode: str = default("lidar.mode"),
        beams: int = default("lidar.beams"),
        range_max: float = default("lidar.range_max"),
        pwm: int = default("lidar.pwm"),
        mount_yaw_deg: float = default("lidar.mount_yaw_deg"),
        timeout: float = default("lidar.timeout"),
        spinup: float = 3.0,
        answer_timeout: float = 1.0,
        settle: float = 0.01,
        clock: Clock = wall_clock,
    ) -> None:
        if mode not in choices("lidar.mode"):
            raise ValueError(f"mode must be one of {', '.join(choices('lidar.mode'))}, got {mode!r}")
        self.link = SerialLink(port, baudrate, timeout=0.02, dtr=False)
        self.model, self.mode, self.pwm = model, mode, pwm
        self.timeout, self.spinup = timeout, spinup
        self.answer_timeout, self.settle = answer_timeout, settle
        self.assembler = ScanAssembler(
            beams, range_max=range_max, mount_yaw=math.radians(mount_yaw_deg), clock=clock
        )
        self.info: DeviceInfo | None = None
        self.health: tuple[str, int] | None = None
        self.counts: dict[str, int] = dict.fromkeys(("scans", "restarts", "resets", "no_answer"), 0)
        self._skipped = 0
        self._decoder: StandardDecoder | CapsuleDecoder | None = None
        self._family = ""
        self._scans: Newest[Scan] = Newest()
        self._reader_stop = threading.Event()
        self._reader: threading.Thread | None = None
        super().__init__(clock=clock)

    @classmethod
    def from_config(cls, config: Config, **kwargs: Any) -> RPLidar:
        """The lidar of the ``[lidar]`` section."""
        c = config["lidar"]
        keys = ("port", "baudrate", "model", "mode", "beams", "range_max", "pwm", "mount_yaw_deg", "timeout")
        return cls(**{**{k: c[k] for k in keys}, **kwargs})

    @property
    def skipped_bytes(self) -> int:
        """Bytes skipped while resynchronising, over the driver's life."""
        d = self._decoder
        return self._skipped + (d.skipped_bytes if d is not None else 0)

    @property
    def stats(self) -> dict[str, int]:
        """Counters: scans, restarts, resets, skipped bytes, short revolutions."""
        return {
            **self.counts,
            "skipped_bytes": self.skipped_bytes,
            "short_revolutions": self.assembler.short_revolutions,
        }

    # --- Lidar --------------------------------------------------------------------------------

    def _open(self) -> None:
        self.link.open("RPLiDAR", "is it plugged in?")
        self._reader = threading.Thread(target=self._run, name="rplidar-reader", daemon=True)
        self._reader.start()

    def _read(self, timeout: float | None) -> Scan:
        scan = self._scans.take(timeout, self._ended)
        self._check_open()
        if scan is None:
            raise DeviceTimeout(f"no scan from the RPLiDAR within {timeout} s")
        return scan

    def _make_safe(self) -> None:
        self._stop_reader()
        self.link.write(request(CMD_STOP))
        self._motor(False)

    def _close(self) -> None:
        self._stop_reader()
        self.link.close()
        self._scans.wake()  # a reader waiting for a scan sees the device closed

    def _on_lost(self) -> None:
        self._scans.wake()

    def _stop_reader(self) -> None:
        self._reader_stop.set()
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(timeout=3.0)

    # --- reader thread --------------------------------------------------------------------------

    def _run(self) -> None:
        try:
            self._keep_scanning()
        except DeviceLost as exc:  # the port is gone: say so, and leave the reopening to the owner
            self._lose(str(exc))

    def _keep_scanning(self) -> None:
        """Start the scan and stream it, starting over (with backoff) when the device stops answering."""
        retry = Backoff(0.1, 2.0)
        while not self._reader_stop.is_set():
            try:
                leftover = self._start()
            except (DeviceTimeout, ProtocolError, ValueError, struct.error) as exc:
                log.warning("RPLiDAR start failed: %s; retrying in %.1f s", exc, retry.wait)
                self._reader_stop.wait(retry.next())
                continue
            retry.reset()
            try:
                self._stream(leftover)
            except DeviceLost:
                raise
            except Exception:  # a decoder bug must not end the reader: log it and start over
                log.exception("RPLiDAR stream failed; restarting")
            self.counts["restarts"] += 1

    def _start(self) -> bytes:
        self.info = parse_info(self._exchange(request(CMD_GET_INFO), TYPE_INFO))
        self.health = parse_health(self._exchange(request(CMD_GET_HEALTH), TYPE_HEALTH))
        if self.health[0] == "Error":
            log.warning("RPLiDAR protection stop (error code %#06x): resetting", self.health[1])
            self.counts["resets"] += 1
            self._stop_and_flush()
            self.link.write(request(CMD_RESET))
            self._reader_stop.wait(0.05)  # the boot banner is drained by the next exchange
            self.health = parse_health(self._exchange(request(CMD_GET_HEALTH), TYPE_HEALTH))
            if self.health[0] == "Error":
                raise ProtocolError(
                    f"RPLiDAR still in protection stop after reset (code {self.health[1]:#06x})"
                )
        self._family = self.model if self.model != "auto" else ("a1" if self.info.model >> 4 == 1 else "a2")
        self._motor(True)
        if self.mode == "standard":
            self._decoder, req, dtype = StandardDecoder(), request(CMD_SCAN), TYPE_MEASUREMENT
        else:
            working_mode = self._dense_mode() if self.mode == "dense" else None
            dense = working_mode is not None
            self._decoder = CapsuleDecoder(dense=dense)
            req = express_request(working_mode or 0)
            dtype = TYPE_DENSE_CAPSULE if dense else TYPE_CAPSULE
        return self._exchange(req, dtype, payload=False)

    def _dense_mode(self) -> int | None:
        """The scan-mode id whose answer type is the dense capsule (firmware >= 1.24), or None."""
        try:
            count = struct.unpack_from(
                "<H", self._exchange(conf_request(CONF_SCAN_MODE_COUNT), TYPE_CONF), 4
            )[0]
            for mode in range(count):
                if (
                    self._exchange(conf_request(CONF_SCAN_MODE_ANS_TYPE, mode), TYPE_CONF)[4]
                    == TYPE_DENSE_CAPSULE
                ):
                    return mode
        except (DeviceTimeout, IndexError, struct.error):
            pass
        log.warning("RPLiDAR has no dense scan mode; using legacy express capsules")
        return None

    def _motor(self, on: bool) -> None:
        if self._family == "a1":
            self.link.set_dtr(not on)  # DTR low spins the A1 motor; no-op without modem control
        elif self._family:
            self.link.write(pwm_request(self.pwm if on else 0))

    def _stop_and_flush(self) -> None:
        self.link.write(request(CMD_STOP))
        self._reader_stop.wait(self.settle)
        self.link.flush_input()
        deadline = Deadline(0.25)
        while self.link.read(65536) and not deadline.expired:
            pass  # drain what was in flight (scan data, a reset banner)
        self.link.flush_input()

    def _exchange(self, req: bytes, dtype: int, payload: bool = True) -> bytes:
        """Stop, flush, send ``req`` and return the answer's payload (or, for a stream, what followed)."""
        self._stop_and_flush()
        self.link.write(req)
        buf = bytearray()
        deadline = Deadline(self.answer_timeout)
        while not deadline.expired and not self._reader_stop.is_set():
            buf += self.link.read(4096)
            found = find_descriptor(buf, dtype)
            if found is not None:
                desc, end = found
                if not payload:
                    self._skipped += end - 7
                    return bytes(buf[end:])
                if len(buf) >= end + desc.length:
                    return bytes(buf[end : end + desc.length])
        self.counts["no_answer"] += 1
        raise DeviceTimeout(f"no answer of type {dtype:#04x} to {req.hex(' ')} in {self.answer_timeout} s")

    def _stream(self, leftover: bytes) -> None:
        decoder = self._decoder
        assert decoder is not None
        self.assembler.reset()
        last_valid = time.monotonic() + max(0.0, self.spinup - self.timeout)  # a motor may need to spin up
        data = leftover
        while not self._reader_stop.is_set():
            if data:
                samples = decoder.feed(data)
                if len(samples):
                    last_valid = time.monotonic()
                    for scan in self.assembler.add(samples):
                        self.counts["scans"] += 1
                        self._scans.put(scan)
            if time.monotonic() - last_valid > self.timeout:
                log.warning("no valid RPLiDAR sample for %.1f s: restarting the scan", self.timeout)
                break
            if self._reader_stop.wait(STREAM_BATCH):
                break
            data = self.link.read(65536)
        self._skipped += decoder.skipped_bytes
        self._decoder = None
