"""The course as ``visualization_msgs/MarkerArray`` in the ``map`` frame: the centre line and the obstacles.

The sim publishes it on ``course`` now and then (there is no latching on the bus), so a viewer that
joins late and a replayed log both show the course.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from lira_hw import msgs
from sim.world import WorldSpec

FRAME = "map"
LINE_TOLERANCE = 0.01  # [m] how far the drawn centre line may leave the true one
PUBLISH_EVERY = 25  # sim periods between two publications (5 s of sim time at 5 Hz)


def _marker(spec: WorldSpec, marker_id: int, kind: int, **fields: Any) -> Any:
    t = msgs.T
    fields.setdefault(
        "pose",
        t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
            orientation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )
    return t["visualization_msgs/msg/Marker"](
        header=msgs.header(0.0, FRAME),
        ns=f"{spec.name}/{spec.seed}",
        id=marker_id,
        type=kind,
        action=0,
        lifetime=t["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
        frame_locked=False,
        points=fields.pop("points", []),
        colors=[],
        texture_resource="",
        texture=t["sensor_msgs/msg/CompressedImage"](
            header=msgs.header(0.0, ""), format="", data=np.zeros(0, np.uint8)
        ),
        uv_coordinates=[],
        text="",
        mesh_resource="",
        mesh_file=t["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, np.uint8)),
        mesh_use_embedded_materials=False,
        **fields,
    )


def course_markers(spec: WorldSpec) -> Any:
    """The centre line (black when painted, grey when not) and every obstacle, in ``map``."""
    t = msgs.T
    marker = t["visualization_msgs/msg/Marker"]
    point, color, vector = (
        t["geometry_msgs/msg/Point"],
        t["std_msgs/msg/ColorRGBA"],
        t["geometry_msgs/msg/Vector3"],
    )
    line = spec.line
    keep = line.simplified(LINE_TOLERANCE)
    shade = 0.05 if spec.painted else 0.6
    markers = [
        _marker(
            spec,
            0,
            marker.LINE_STRIP,
            points=[point(x=float(x), y=float(y), z=0.0) for x, y in line.points[keep]],
            scale=vector(x=spec.line_width, y=0.0, z=0.0),
            color=color(r=shade, g=shade, b=shade, a=1.0),
        )
    ]
    for i, ob in enumerate(spec.obstacles, start=1):
        cylinder = ob.shape == "cylinder"
        markers.append(
            _marker(
                spec,
                i,
                marker.CYLINDER if cylinder else marker.CUBE,
                pose=t["geometry_msgs/msg/Pose"](
                    position=point(x=ob.x, y=ob.y, z=ob.height / 2),
                    orientation=t["geometry_msgs/msg/Quaternion"](
                        x=0.0, y=0.0, z=math.sin(ob.yaw / 2), w=math.cos(ob.yaw / 2)
                    ),
                ),
                scale=vector(x=ob.width if cylinder else ob.length, y=ob.width, z=ob.height),
                color=color(r=0.1, g=0.1, b=0.1, a=0.9),
            )
        )
    return t["visualization_msgs/msg/MarkerArray"](markers=markers)
