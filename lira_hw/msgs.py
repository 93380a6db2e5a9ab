"""ROS 2 (Jazzy) message types through ``rosbags``, LIRA's own types, CDR, and interface conversions.

Everything on the bus and in the logs is a standard ROS 2 message, CDR-encoded, so a log reads like a
ROS 2 bag. LIRA's per-tick record (``lira_msgs/msg/Decision``) and the simulator's ground truth
(``lira_msgs/msg/GroundTruth``) are registered in the same typestore and travel the same way.
"""

from __future__ import annotations

import functools
import math
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from lira_hw.errors import ProtocolError
from lira_hw.geometry import quaternion_of_yaw, yaw_of_quaternion
from lira_hw.interfaces import Frame, Imu, Odometry, Range, Scan, Twist

DECISION_MSG = """\
builtin_interfaces/Time stamp
string strategy
string source
float64 linear
float64 angular
bool queried
bool labelled
string label_source
float64 label_linear
float64 label_angular
string[] policy_names
float64[] policy_linear
float64[] policy_angular
float64[] policy_variance
float64 theta
string long_term_expert
uint32 novice_size
string reason
"""

GROUND_TRUTH_MSG = """\
builtin_interfaces/Time stamp
string world
uint32 seed
float64 x
float64 y
float64 yaw
float64 distance
float64 progress
float64 course_length
bool collision
uint32 collisions
bool done
"""

CUSTOM_TYPES: dict[str, str] = {
    "lira_msgs/msg/Decision": DECISION_MSG,
    "lira_msgs/msg/GroundTruth": GROUND_TRUTH_MSG,
}

typestore = get_typestore(Stores.ROS2_JAZZY)
for _name, _text in CUSTOM_TYPES.items():
    typestore.register(get_types_from_msg(_text, _name))

T: dict[str, type] = typestore.types
Time = T["builtin_interfaces/msg/Time"]
Header = T["std_msgs/msg/Header"]


def encode(msg: Any) -> bytes:
    """CDR bytes (with the 4-byte encapsulation header) of a rosbags message."""
    return bytes(typestore.serialize_cdr(msg, msg.__msgtype__))


def decode(data: bytes | bytearray | memoryview, msgtype: str) -> Any:
    """The message of type ``msgtype`` in ``data``; ``ProtocolError`` when the bytes are not one."""
    try:
        return typestore.deserialize_cdr(bytes(data), msgtype)
    except Exception as exc:  # rosbags raises assorted errors on truncated or foreign bytes
        raise ProtocolError(f"not a valid {msgtype}: {exc}") from None


def msgdef(msgtype: str) -> str:
    """The full ``ros2msg`` definition text (with dependencies), as an MCAP schema wants it."""
    return typestore.generate_msgdef(msgtype, ros_version=2)[0]


def type_hash(msgtype: str) -> str:
    """The RIHS01 type hash that ``ros2 bag`` and rmw_zenoh expect."""
    return typestore.hash_rihs01(msgtype)


# ---------------------------------------------------------------------------------------------
# Time


def time_msg(t: float) -> Any:
    """``builtin_interfaces/Time`` for ``t`` seconds."""
    sec = math.floor(t)
    return Time(sec=int(sec), nanosec=min(round((t - sec) * 1e9), 999_999_999))


def header(t: float, frame_id: str) -> Any:
    """``std_msgs/Header`` stamped ``t`` in ``frame_id``."""
    return Header(stamp=time_msg(t), frame_id=frame_id)


def seconds(time: Any) -> float:
    """Seconds of a ``builtin_interfaces/Time``."""
    return time.sec + time.nanosec * 1e-9


@functools.cache
def stamped(msgtype: str) -> bool:
    """True when messages of ``msgtype`` carry the stamp ``stamp_of`` reads (a tf or a Twist do not)."""
    fields = {name for name, _ in typestore.fielddefs[msgtype][1]}
    return bool(fields & {"header", "stamp", "clock"})


def stamp_of(msg: Any) -> float | None:
    """The stamp of a message in seconds (header stamp, ``stamp`` or ``clock`` field), or None."""
    if hasattr(msg, "header"):
        return seconds(msg.header.stamp)
    if hasattr(msg, "stamp"):
        return seconds(msg.stamp)
    if hasattr(msg, "clock"):
        return seconds(msg.clock)
    return None


def clock_msg(t: float) -> Any:
    """``rosgraph_msgs/Clock`` for sim time ``t``."""
    return T["rosgraph_msgs/msg/Clock"](clock=time_msg(t))


# ---------------------------------------------------------------------------------------------
# Interface values <-> messages


def scan_to_msg(scan: Scan) -> Any:
    """``sensor_msgs/LaserScan`` of a ``Scan``."""
    n = len(scan.ranges)
    return T["sensor_msgs/msg/LaserScan"](
        header=header(scan.stamp, scan.frame_id),
        angle_min=float(scan.angle_min),
        angle_max=float(scan.angle_min + scan.angle_increment * max(n - 1, 0)),
        angle_increment=float(scan.angle_increment),
        time_increment=float(scan.scan_time / n) if n else 0.0,
        scan_time=float(scan.scan_time),
        range_min=float(scan.range_min),
        range_max=float(scan.range_max),
        ranges=np.asarray(scan.ranges, dtype=np.float32),
        intensities=np.asarray(scan.intensities, dtype=np.float32),
    )


def msg_to_scan(msg: Any) -> Scan:
    """A ``Scan`` of a ``sensor_msgs/LaserScan``."""
    return Scan(
        stamp=seconds(msg.header.stamp),
        angle_min=float(msg.angle_min),
        angle_increment=float(msg.angle_increment),
        ranges=np.asarray(msg.ranges, dtype=np.float32),
        intensities=np.asarray(msg.intensities, dtype=np.float32),
        range_min=float(msg.range_min),
        range_max=float(msg.range_max),
        scan_time=float(msg.scan_time),
        frame_id=msg.header.frame_id,
    )


def frame_to_image(frame: Frame) -> Any:
    """``sensor_msgs/Image`` (mono8 or rgb8) of a ``Frame``."""
    img = np.ascontiguousarray(frame.image, dtype=np.uint8)
    h, w = img.shape[:2]
    channels = 1 if img.ndim == 2 else img.shape[2]
    return T["sensor_msgs/msg/Image"](
        header=header(frame.stamp, frame.frame_id),
        height=h,
        width=w,
        encoding=frame.encoding,
        is_bigendian=0,
        step=w * channels,
        data=img.reshape(-1),
    )


def image_to_frame(msg: Any) -> Frame:
    """A ``Frame`` of a mono8 or rgb8 ``sensor_msgs/Image``; ``ProtocolError`` for other encodings."""
    channels = {"mono8": 1, "rgb8": 3, "bgr8": 3}.get(msg.encoding)
    if channels is None:
        raise ProtocolError(f"unsupported image encoding {msg.encoding!r}")
    data = np.asarray(msg.data, dtype=np.uint8)
    if data.size != msg.height * msg.step or msg.step != msg.width * channels:
        raise ProtocolError(
            f"image of {data.size} bytes does not match {msg.width}x{msg.height} {msg.encoding}"
        )
    img = data.reshape(msg.height, msg.width) if channels == 1 else data.reshape(msg.height, msg.width, 3)
    if msg.encoding == "bgr8":
        img = img[..., ::-1]
    return Frame(seconds(msg.header.stamp), np.ascontiguousarray(img), msg.header.frame_id)


def frame_to_compressed(frame: Frame, quality: int = 85) -> Any:
    """``sensor_msgs/CompressedImage`` (JPEG) of a ``Frame``: the camera's own JPEG untouched when it has
    one, else encoded at ``quality`` (needs OpenCV, the ``hw`` extra)."""
    if frame.jpeg is None:
        from lira_hw import jpeg

        data = jpeg.encode(frame.image, quality)
    else:
        data = frame.jpeg
    return T["sensor_msgs/msg/CompressedImage"](
        header=header(frame.stamp, frame.frame_id), format="jpeg", data=np.frombuffer(data, np.uint8)
    )


def compressed_to_frame(msg: Any) -> Frame:
    """A ``Frame`` (rgb8, or mono8 for a gray JPEG) of a ``sensor_msgs/CompressedImage``."""
    import cv2

    img = cv2.imdecode(np.asarray(msg.data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ProtocolError(f"cannot decode a {msg.format!r} image of {len(msg.data)} bytes")
    if img.ndim == 3:
        img = np.ascontiguousarray(img[..., 2::-1])
    return Frame(seconds(msg.header.stamp), img, msg.header.frame_id)


def _quaternion(q: tuple[float, float, float, float]) -> Any:
    x, y, z, w = q
    return T["geometry_msgs/msg/Quaternion"](x=float(x), y=float(y), z=float(z), w=float(w))


def _vector3(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    return T["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))


def pose_msg(x: float, y: float, yaw: float, z: float = 0.0) -> Any:
    """``geometry_msgs/Pose`` at (x, y, z) heading ``yaw``."""
    return T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=float(z)),
        orientation=_quaternion(quaternion_of_yaw(yaw)),
    )


def marker_msg(
    frame_id: str,
    ns: str,
    marker_id: int,
    kind: int,
    pose: Any,
    scale: tuple[float, float, float],
    rgba: tuple[float, float, float, float],
    *,
    points: Any = (),
    frame_locked: bool = False,
    stamp: float = 0.0,
) -> Any:
    """A ``visualization_msgs/Marker`` to add (``kind`` one of its constants: CUBE, LINE_STRIP...)."""
    marker = T["visualization_msgs/msg/Marker"]
    empty = np.zeros(0, dtype=np.uint8)
    return marker(
        header=header(stamp, frame_id),
        ns=ns,
        id=int(marker_id),
        type=int(kind),
        action=marker.ADD,
        pose=pose,
        scale=_vector3(*scale),
        color=T["std_msgs/msg/ColorRGBA"](r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]),
        lifetime=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),
        frame_locked=frame_locked,
        points=[T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=float(z)) for x, y, z in points],
        colors=[],
        texture_resource="",
        texture=T["sensor_msgs/msg/CompressedImage"](header=header(0.0, ""), format="", data=empty),
        uv_coordinates=[],
        text="",
        mesh_resource="",
        mesh_file=T["visualization_msgs/msg/MeshFile"](filename="", data=empty),
        mesh_use_embedded_materials=False,
    )


def twist_to_msg(twist: Twist) -> Any:
    """``geometry_msgs/Twist`` of a ``Twist`` (linear x, angular z)."""
    return T["geometry_msgs/msg/Twist"](linear=_vector3(twist.linear), angular=_vector3(z=twist.angular))


def msg_to_twist(msg: Any) -> Twist:
    """A ``Twist`` of a ``geometry_msgs/Twist`` or ``TwistStamped`` (Nav2's on Jazzy; the stamp is not
    used: the driver's watchdog times commands by arrival); non-finite values become a stop."""
    if msg.__msgtype__ == "geometry_msgs/msg/TwistStamped":
        msg = msg.twist
    linear, angular = float(msg.linear.x), float(msg.angular.z)
    if not (math.isfinite(linear) and math.isfinite(angular)):
        return Twist()
    return Twist(linear, angular)


def odometry_to_msg(odom: Odometry) -> Any:
    """``nav_msgs/Odometry`` of an ``Odometry``."""
    pose = pose_msg(odom.x, odom.y, odom.yaw)
    twist = T["geometry_msgs/msg/Twist"](linear=_vector3(odom.linear), angular=_vector3(z=odom.angular))
    covariance = np.zeros(36, dtype=np.float64)
    return T["nav_msgs/msg/Odometry"](
        header=header(odom.stamp, odom.frame_id),
        child_frame_id=odom.child_frame_id,
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=covariance),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=covariance.copy()),
    )


def msg_to_odometry(msg: Any) -> Odometry:
    """An ``Odometry`` of a ``nav_msgs/Odometry``."""
    p, t = msg.pose.pose, msg.twist.twist
    q = p.orientation
    return Odometry(
        stamp=seconds(msg.header.stamp),
        x=float(p.position.x),
        y=float(p.position.y),
        yaw=yaw_of_quaternion(q.x, q.y, q.z, q.w),
        linear=float(t.linear.x),
        angular=float(t.angular.z),
        frame_id=msg.header.frame_id,
        child_frame_id=msg.child_frame_id,
    )


def transform_msg(
    stamp: float,
    parent: str,
    child: str,
    xyz: tuple[float, float, float],
    yaw: float = 0.0,
    pitch: float = 0.0,
) -> Any:
    """``geometry_msgs/TransformStamped``: ``child`` at ``xyz`` in ``parent``, turned by yaw and pitch."""
    return T["geometry_msgs/msg/TransformStamped"](
        header=header(stamp, parent),
        child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](
            translation=_vector3(*xyz), rotation=_quaternion(quaternion_of_yaw(yaw, pitch))
        ),
    )


def tf_msg(transforms: list[Any]) -> Any:
    """``tf2_msgs/TFMessage`` of transforms."""
    return T["tf2_msgs/msg/TFMessage"](transforms=transforms)


def odometry_to_tf(odom: Odometry) -> Any:
    """The ``odom -> base_link`` transform of an ``Odometry``, as ``tf2_msgs/TFMessage``."""
    return tf_msg(
        [transform_msg(odom.stamp, odom.frame_id, odom.child_frame_id, (odom.x, odom.y, 0.0), odom.yaw)]
    )


def joy_to_msg(stamp: float, axes: tuple[float, ...], buttons: tuple[int, ...]) -> Any:
    """``sensor_msgs/Joy`` of raw axes and buttons (ROS joy convention: forward and left are +1)."""
    return T["sensor_msgs/msg/Joy"](
        header=header(stamp, "joy"),
        axes=np.asarray(axes, dtype=np.float32),
        buttons=np.asarray(buttons, dtype=np.int32),
    )


def battery_to_msg(stamp: float, voltage: float) -> Any:
    """``sensor_msgs/BatteryState`` with the voltage; the rest unknown (NaN), as REP 147 asks."""
    bs = T["sensor_msgs/msg/BatteryState"]
    nan = float("nan")
    return bs(
        header=header(stamp, "base_link"),
        voltage=float(voltage),
        temperature=nan,
        current=nan,
        charge=nan,
        capacity=nan,
        design_capacity=nan,
        percentage=nan,
        power_supply_status=bs.POWER_SUPPLY_STATUS_UNKNOWN,
        power_supply_health=bs.POWER_SUPPLY_HEALTH_UNKNOWN,
        power_supply_technology=bs.POWER_SUPPLY_TECHNOLOGY_UNKNOWN,
        present=True,
        cell_voltage=np.zeros(0, dtype=np.float32),
        cell_temperature=np.zeros(0, dtype=np.float32),
        location="",
        serial_number="",
    )


def range_to_msg(reading: Range) -> Any:
    """``sensor_msgs/Range`` (infrared) of a ``Range``."""
    rt = T["sensor_msgs/msg/Range"]
    return rt(
        header=header(reading.stamp, reading.frame_id),
        radiation_type=rt.INFRARED,
        field_of_view=float(reading.field_of_view),
        min_range=float(reading.min_range),
        max_range=float(reading.max_range),
        range=float(reading.range),
        variance=0.0,
    )


def imu_to_msg(imu: Imu) -> Any:
    """``sensor_msgs/Imu`` of an ``Imu`` (covariances unknown: zero)."""
    zeros = np.zeros(9, dtype=np.float64)
    return T["sensor_msgs/msg/Imu"](
        header=header(imu.stamp, imu.frame_id),
        orientation=_quaternion(imu.orientation),
        orientation_covariance=zeros,
        angular_velocity=_vector3(*imu.angular_velocity),
        angular_velocity_covariance=zeros.copy(),
        linear_acceleration=_vector3(*imu.linear_acceleration),
        linear_acceleration_covariance=zeros.copy(),
    )


def bool_msg(value: bool) -> Any:
    """``std_msgs/Bool`` (the query light)."""
    return T["std_msgs/msg/Bool"](data=bool(value))


def decision_msg(stamp: float, **fields: Any) -> Any:
    """``lira_msgs/msg/Decision`` from field values; list fields become arrays, missing ones defaults."""
    defaults: dict[str, Any] = {
        "strategy": "",
        "source": "none",
        "linear": 0.0,
        "angular": 0.0,
        "queried": False,
        "labelled": False,
        "label_source": "",
        "label_linear": 0.0,
        "label_angular": 0.0,
        "policy_names": [],
        "policy_linear": [],
        "policy_angular": [],
        "policy_variance": [],
        "theta": 0.0,
        "long_term_expert": "",
        "novice_size": 0,
        "reason": "",
    }
    unknown = set(fields) - set(defaults)
    if unknown:
        raise ValueError(f"unknown Decision fields: {', '.join(sorted(unknown))}")
    values = {**defaults, **fields}
    for name in ("policy_linear", "policy_angular", "policy_variance"):
        values[name] = np.asarray(values[name], dtype=np.float64)
    values["policy_names"] = [str(n) for n in values["policy_names"]]
    values["novice_size"] = int(values["novice_size"])
    return T["lira_msgs/msg/Decision"](stamp=time_msg(stamp), **values)


def to_plain(msg: Any) -> Any:
    """A message as plain Python (dicts with the ROS field names, lists, numbers) for JSON output."""
    if hasattr(msg, "__msgtype__"):
        return {
            name: to_plain(getattr(msg, name))
            for name in msg.__dataclass_fields__
            if not name.startswith("__")
        }
    if isinstance(msg, np.ndarray):
        return [to_plain(v) for v in msg.tolist()]
    if isinstance(msg, list | tuple):
        return [to_plain(v) for v in msg]
    if isinstance(msg, float) and not math.isfinite(msg):
        return None if math.isnan(msg) else ("inf" if msg > 0 else "-inf")
    return msg
