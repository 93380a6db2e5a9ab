"""The robot's static frames (REP 105): where the lidar and the camera sit on ``base_link``, for tf.

With these on ``tf_static`` and ``odom -> base_link`` on ``tf``, RViz and Foxglove draw the scan and
the camera in place. The mounts are config: ``lidar.mount_xyz``, ``camera.mount_xyz`` and
``camera.mount_pitch_deg``.
"""

from __future__ import annotations

import math
from typing import Any

from lira_hw import msgs
from lira_hw.config import Config


def static_transforms(config: Config, stamp: float) -> Any:
    """``tf2_msgs/TFMessage`` with ``base_link -> laser`` and ``base_link -> camera``."""
    cam = config["camera"]
    return msgs.tf_msg(
        [
            msgs.transform_msg(stamp, "base_link", "laser", tuple(config["lidar"]["mount_xyz"])),
            msgs.transform_msg(
                stamp,
                "base_link",
                "camera",
                tuple(cam["mount_xyz"]),
                pitch=math.radians(cam["mount_pitch_deg"]),
            ),
        ]
    )
