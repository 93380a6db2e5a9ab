"""Husarion ROSbot 2 / 2R / 2 PRO base: rosserial (ROS 1 firmware) or micro-ROS (ROS 2 firmware)."""

from drivers.rosbot.base import RosbotBase
from drivers.rosbot.microros import MicroRosBase

__all__ = ["MicroRosBase", "RosbotBase"]
