"""USB camera through OpenCV: a V4L2 index ("0"), a device path, or any OpenCV source (a video file)."""

from drivers.camera.opencv import OpenCVCamera

__all__ = ["OpenCVCamera"]
