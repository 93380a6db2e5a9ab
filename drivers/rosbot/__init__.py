"""Husarion ROSbot 2 / 2R / 2 PRO base: rosserial (ROS 1 firmware) or micro-ROS (ROS 2 firmware).

``open_base`` (the ``hw`` backend's base) opens the driver of whichever firmware answers.
"""

from drivers.rosbot.base import open_base
from drivers.rosbot.microros import MicroRosBase
from drivers.rosbot.rosserial_base import RosserialBase

__all__ = ["MicroRosBase", "RosserialBase", "open_base"]
