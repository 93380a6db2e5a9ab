"""Husarion ROSbot 2 base over rosserial (the ROS 1 CORE2 firmware)."""

from drivers.rosbot.base import RosbotBase

__all__ = ["RosbotBase"]
