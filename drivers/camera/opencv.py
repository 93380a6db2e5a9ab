"""OpenCVCamera: a grabber thread keeps the newest frame (no V4L2 queue lag), ``read`` returns it as rgb8.

The camera is asked for MJPEG; when it delivers it (as most USB cameras do at 640x480, 30 Hz), the
grabber keeps the JPEG bytes undecoded and ``read`` returns them with their grayscale decode, so the
driver node publishes them untouched (as ``usb_cam`` does). Otherwise frames come decoded, as rgb8.
A video file is paced at ``rate`` and loops (an MJPEG file is read as its raw JPEG packets); a device
that stops delivering (an unplugged USB camera) is DOWN: ``read()`` raises ``DeviceLost`` and the
driver node's supervisor opens it anew.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from drivers.newest import Newest
from lira_hw import jpeg
from lira_hw.config import Config
from lira_hw.errors import DeviceError, DeviceTimeout, ProtocolError
from lira_hw.interfaces import Camera, Clock, Frame, wall_clock

MJPG = cv2.VideoWriter_fourcc(*"MJPG")


def open_capture(source: str, width: int, height: int, rate: float) -> cv2.VideoCapture | None:
    """A VideoCapture for ``source`` ("0" = /dev/video0 by V4L2) with size and rate set; None if it fails.

    MJPEG is asked for, and where the source gives it, its frames come as undecoded JPEG buffers.
    """
    cap = cv2.VideoCapture(int(source), cv2.CAP_V4L2) if source.isdigit() else cv2.VideoCapture(source)
    if not cap.isOpened():
        cap.release()
        return None
    if Path(source).is_file():
        if int(cap.get(cv2.CAP_PROP_FOURCC)) == MJPG:
            cap.set(cv2.CAP_PROP_FORMAT, -1)  # FFmpeg: the raw packets, each one JPEG
    else:
        cap.set(cv2.CAP_PROP_FOURCC, MJPG)  # before the size: V4L2 picks sizes per format
        if int(cap.get(cv2.CAP_PROP_FOURCC)) == MJPG:
            cap.set(cv2.CAP_PROP_CONVERT_RGB, 0)  # V4L2: the camera's JPEG buffer, undecoded
    cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
    cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
    cap.set(cv2.CAP_PROP_FPS, rate)
    cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
    return cap


class OpenCVCamera(Camera):
    """A camera read with OpenCV; frames are resized to ``width`` x ``height`` when the source differs."""

    def __init__(
        self,
        source: str = "0",
        *,
        width: int = 640,
        height: int = 480,
        rate: float = 30.0,
        loop: bool = True,
        clock: Clock = wall_clock,
    ) -> None:
        self.source = str(source)
        self.size = (int(width), int(height))
        self.rate = float(rate)
        self.loop = loop
        self.is_file = Path(self.source).is_file()
        self.counts = dict.fromkeys(("frames", "failed_reads", "bad_jpegs"), 0)
        self._cap: cv2.VideoCapture | None = None
        self._frames: Newest[tuple[float, np.ndarray | bytes]] = Newest()  # stamp, rgb8 image or JPEG
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        super().__init__(clock=clock)

    @classmethod
    def from_config(cls, config: Config, **kwargs: Any) -> OpenCVCamera:
        """The camera of the ``[camera]`` section."""
        c = config["camera"]
        return cls(
            **{"source": c["source"], "width": c["width"], "height": c["height"], "rate": c["rate"], **kwargs}
        )

    def _open(self) -> None:
        self._cap = open_capture(self.source, *self.size, self.rate)
        if self._cap is None:
            raise DeviceError(f"camera: cannot open {self.source!r} (is it plugged in? try `lira-hw probe`)")
        self._thread = threading.Thread(target=self._run, name="camera-grabber", daemon=True)
        self._thread.start()

    def _close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self._cap is not None:
            self._cap.release()
        self._frames.wake()

    def _read(self, timeout: float | None) -> Frame:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            left = None if deadline is None else max(0.0, deadline - time.monotonic())
            taken = self._frames.take(left, self._ended)
            self._check_open()
            if taken is None:
                raise DeviceTimeout(f"no frame from camera {self.source!r} within {timeout} s")
            stamp, payload = taken
            if isinstance(payload, np.ndarray):
                return Frame(stamp, payload)
            try:
                return jpeg.gray_frame(stamp, payload)  # decoded here: frames nobody reads cost nothing
            except ProtocolError:
                self.counts["bad_jpegs"] += 1  # garbage from the camera: skipped, counted

    def _on_lost(self) -> None:
        self._frames.wake()

    def _run(self) -> None:
        period = 1.0 / self.rate
        next_due = time.monotonic()
        cap = self._cap
        assert cap is not None
        while not self._stop.is_set():
            ok, bgr = cap.read()
            if not ok and self.is_file and self.loop:
                cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                ok, bgr = cap.read()
            if not ok:
                self.counts["failed_reads"] += 1
                self._lose(f"camera {self.source!r} stopped delivering")
                return
            if self.is_file:  # a file would read as fast as it decodes: pace it
                next_due += period
                wait = next_due - time.monotonic()
                if wait > 0 and self._stop.wait(wait):
                    break
                next_due = max(next_due, time.monotonic() - period)
            self._publish(bgr)

    def _publish(self, buffer: np.ndarray) -> None:
        payload: np.ndarray | bytes
        if jpeg.is_jpeg(buffer):
            payload = buffer.tobytes()  # the camera's JPEG, as it came
        else:
            bgr = buffer
            if (bgr.shape[1], bgr.shape[0]) != self.size:
                bgr = cv2.resize(bgr, self.size, interpolation=cv2.INTER_AREA)
            code = cv2.COLOR_BGR2RGB if bgr.ndim == 3 else cv2.COLOR_GRAY2RGB
            payload = np.ascontiguousarray(cv2.cvtColor(bgr, code))
        self.counts["frames"] += 1
        self._frames.put((self.clock(), payload))
