"""The course as ``visualization_msgs/MarkerArray`` in the ``map`` frame: the centre line, the obstacles
and the walls.

The sim publishes it on ``course`` now and then (the bus does not latch), so a viewer that joins late
and a replayed log both show the course.
"""

from __future__ import annotations

from typing import Any

from lira_hw import msgs
from sim.world import WALL_SHADE, WorldSpec

FRAME = "map"
LINE_TOLERANCE = 0.01  # [m] how far the drawn centre line may leave the true one
PUBLISH_EVERY = 25  # sim periods between two publications (5 s of sim time at 5 Hz)


def course_markers(spec: WorldSpec) -> Any:
    """The centre line (in its paint when painted, grey when not), every obstacle and wall, in ``map``."""
    marker = msgs.T["visualization_msgs/msg/Marker"]
    ns = f"{spec.name}/{spec.seed}"
    line = spec.line
    shade = spec.line_shade if spec.painted else 0.6
    markers = [
        msgs.marker_msg(
            FRAME,
            ns,
            0,
            marker.LINE_STRIP,
            msgs.pose_msg(0.0, 0.0, 0.0),
            (spec.line_width, 0.0, 0.0),
            (shade, shade, shade, 1.0),
            points=[(x, y, 0.0) for x, y in line.points[line.simplified(LINE_TOLERANCE)]],
        )
    ]
    shades = [spec.obstacle_shade] * len(spec.obstacles) + [WALL_SHADE] * len(spec.walls)
    for i, (ob, grey) in enumerate(zip(spec.solids, shades, strict=True), start=1):
        cylinder = ob.shape == "cylinder"
        markers.append(
            msgs.marker_msg(
                FRAME,
                ns,
                i,
                marker.CYLINDER if cylinder else marker.CUBE,
                msgs.pose_msg(ob.x, ob.y, ob.yaw, ob.height / 2),
                (ob.width if cylinder else ob.length, ob.width, ob.height),
                (grey, grey, grey, 0.9),
            )
        )
    return msgs.T["visualization_msgs/msg/MarkerArray"](markers=markers)
