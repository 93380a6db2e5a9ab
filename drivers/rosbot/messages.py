"""Serialization of the messages the ROSbot firmwares exchange, from one table of layouts.

``serialize(type, dict)`` and ``deserialize(type, bytes)`` walk the layouts below in ROS 1 form
(little-endian, strings and variable arrays with a u32 length, fixed arrays bare), so the rosserial
driver and its firmware emulator share one definition of every message. ``CDR`` does the same in
ROS 2 form for the micro-ROS firmware: classic CDR, each primitive aligned to its size from the
sample's first byte, strings with their NUL (a length of 0 is an empty string), ROS 2 headers.
Missing fields serialize as zero.
"""

from __future__ import annotations

import struct
from typing import Any

_SCALARS: dict[str, struct.Struct] = {
    "bool": struct.Struct("<B"),
    "uint8": struct.Struct("<B"),
    "int8": struct.Struct("<b"),
    "uint16": struct.Struct("<H"),
    "uint32": struct.Struct("<I"),
    "int32": struct.Struct("<i"),
    "float32": struct.Struct("<f"),
    "float64": struct.Struct("<d"),
}
_U32 = _SCALARS["uint32"]

_COV9 = "float64[9]"
LAYOUTS: dict[str, list[tuple[str, str]]] = {
    "time": [("secs", "uint32"), ("nsecs", "uint32")],
    "std_msgs/Header": [("seq", "uint32"), ("stamp", "time"), ("frame_id", "string")],
    "std_msgs/Time": [("data", "time")],
    "std_msgs/UInt8": [("data", "uint8")],
    "std_msgs/UInt32": [("data", "uint32")],
    "geometry_msgs/Vector3": [("x", "float64"), ("y", "float64"), ("z", "float64")],
    "geometry_msgs/Point": [("x", "float64"), ("y", "float64"), ("z", "float64")],
    "geometry_msgs/Quaternion": [("x", "float64"), ("y", "float64"), ("z", "float64"), ("w", "float64")],
    "geometry_msgs/Twist": [("linear", "geometry_msgs/Vector3"), ("angular", "geometry_msgs/Vector3")],
    "geometry_msgs/Pose": [("position", "geometry_msgs/Point"), ("orientation", "geometry_msgs/Quaternion")],
    "geometry_msgs/PoseStamped": [("header", "std_msgs/Header"), ("pose", "geometry_msgs/Pose")],
    "sensor_msgs/Range": [
        ("header", "std_msgs/Header"),
        ("radiation_type", "uint8"),
        ("field_of_view", "float32"),
        ("min_range", "float32"),
        ("max_range", "float32"),
        ("range", "float32"),
    ],
    "sensor_msgs/BatteryState": [  # Noetic layout (the firmware's default build)
        ("header", "std_msgs/Header"),
        ("voltage", "float32"),
        ("temperature", "float32"),
        ("current", "float32"),
        ("charge", "float32"),
        ("capacity", "float32"),
        ("design_capacity", "float32"),
        ("percentage", "float32"),
        ("power_supply_status", "uint8"),
        ("power_supply_health", "uint8"),
        ("power_supply_technology", "uint8"),
        ("present", "bool"),
        ("cell_voltage", "float32[]"),
        ("cell_temperature", "float32[]"),
        ("location", "string"),
        ("serial_number", "string"),
    ],
    "sensor_msgs/BatteryState@melodic": [
        ("header", "std_msgs/Header"),
        ("voltage", "float32"),
        ("current", "float32"),
        ("charge", "float32"),
        ("capacity", "float32"),
        ("design_capacity", "float32"),
        ("percentage", "float32"),
        ("power_supply_status", "uint8"),
        ("power_supply_health", "uint8"),
        ("power_supply_technology", "uint8"),
        ("present", "bool"),
        ("cell_voltage", "float32[]"),
        ("location", "string"),
        ("serial_number", "string"),
    ],
    "sensor_msgs/Imu": [
        ("header", "std_msgs/Header"),
        ("orientation", "geometry_msgs/Quaternion"),
        ("orientation_covariance", _COV9),
        ("angular_velocity", "geometry_msgs/Vector3"),
        ("angular_velocity_covariance", _COV9),
        ("linear_acceleration", "geometry_msgs/Vector3"),
        ("linear_acceleration_covariance", _COV9),
    ],
    "sensor_msgs/JointState": [
        ("header", "std_msgs/Header"),
        ("name", "string[]"),
        ("position", "float64[]"),
        ("velocity", "float64[]"),
        ("effort", "float64[]"),
    ],
    "rosbot_ekf/ConfigurationRequest": [("command", "string"), ("data", "string")],
    "rosbot_ekf/ConfigurationResponse": [("data", "string"), ("result", "uint8")],
    "rosserial_msgs/TopicInfo": [
        ("topic_id", "uint16"),
        ("topic_name", "string"),
        ("message_type", "string"),
        ("md5sum", "string"),
        ("buffer_size", "int32"),
    ],
    "rosserial_msgs/Log": [("level", "uint8"), ("msg", "string")],
}

# md5 sums as the firmware announces them (the emulator sends them; the driver only reads types).
MD5: dict[str, str] = {
    "geometry_msgs/Twist": "9f195f881246fdfa2798d1d3eebca84a",
    "std_msgs/UInt32": "304a39449588c7f8ce2df6e8001c5fce",
    "std_msgs/UInt8": "7c8164229e7d2c17eb95e9231617fdee",
    "geometry_msgs/PoseStamped": "d3812c3cbc69362b77dc0b19b345f8f5",
    "sensor_msgs/BatteryState": "4ddae7f048e32fda22cac764685e3974",
    "sensor_msgs/BatteryState@melodic": "476f837fa6771f6e16e3bf4ef96f8770",
    "sensor_msgs/Range": "c005c34273dc426c67a020a87bc24148",
    "sensor_msgs/JointState": "3066dcd76a6cfaef579bd0f34173e9fd",
    "sensor_msgs/Imu": "6a62c6daae103f4ff57a132d6f95cec2",
    "rosbot_ekf/ConfigurationRequest": "b116973260063b7b02b501a288810d3d",
    "rosbot_ekf/ConfigurationResponse": "d26ad64e1f52355ee24245b602a171ba",
}


def layout_for(msgtype: str, md5: str = "") -> str:
    """The layout key of ``msgtype`` as announced with ``md5`` (BatteryState differs by ROS distro)."""
    if msgtype == "sensor_msgs/BatteryState" and md5 == MD5["sensor_msgs/BatteryState@melodic"]:
        return "sensor_msgs/BatteryState@melodic"
    return msgtype


class Codec:
    """``serialize``/``deserialize`` over a table of layouts, in ROS 1 form or (``cdr``) classic CDR."""

    def __init__(self, layouts: dict[str, list[tuple[str, str]]], *, cdr: bool = False) -> None:
        self.layouts = layouts
        self.cdr = cdr

    def serialize(self, msgtype: str, value: dict[str, Any] | None = None) -> bytes:
        """The bytes of ``value`` (nested dicts by field name) as a ``msgtype``."""
        out = bytearray()
        self._write(out, msgtype, value or {})
        return bytes(out)

    def deserialize(self, msgtype: str, data: bytes) -> dict[str, Any]:
        """The nested dict of a ``msgtype`` read from ``data``; ``struct.error``/``ValueError`` when short."""
        value, end = self._read(memoryview(data), 0, msgtype)
        if end > len(data):
            raise ValueError(f"{msgtype} needs {end} bytes, got {len(data)}")
        return value

    def _align(self, pos: int, size: int) -> int:
        return pos + (-pos % size if self.cdr else 0)

    def _write(self, out: bytearray, typ: str, value: Any) -> None:
        if typ in _SCALARS:
            s = _SCALARS[typ]
            out += bytes(self._align(len(out), s.size) - len(out)) + s.pack(value or 0)
        elif typ == "string":
            raw = (value or "").encode() + (b"\0" if self.cdr else b"")
            self._write(out, "uint32", len(raw))
            out += raw
        elif typ.endswith("]"):
            elem, _, size = typ[:-1].partition("[")
            items = list(value or [])
            if size:
                items = (items + [0] * int(size))[: int(size)]
            else:
                self._write(out, "uint32", len(items))
            for item in items:
                self._write(out, elem, item)
        else:
            for name, ftype in self.layouts[typ]:
                self._write(out, ftype, (value or {}).get(name))

    def _read(self, buf: memoryview, pos: int, typ: str) -> tuple[Any, int]:
        if typ in _SCALARS:
            s = _SCALARS[typ]
            pos = self._align(pos, s.size)
            return s.unpack_from(buf, pos)[0], pos + s.size
        if typ == "string":
            n, pos = self._read(buf, pos, "uint32")
            if pos + n > len(buf):
                raise ValueError("string runs past the end of the message")
            raw = bytes(buf[pos : pos + n])
            return (raw[:-1] if self.cdr and raw.endswith(b"\0") else raw).decode("utf-8", "replace"), pos + n
        if typ.endswith("]"):
            elem, _, size = typ[:-1].partition("[")
            if size:
                n = int(size)
            else:
                n, pos = self._read(buf, pos, "uint32")
                if n > len(buf):
                    raise ValueError("array longer than the message")
            items = []
            for _ in range(n):
                item, pos = self._read(buf, pos, elem)
                items.append(item)
            return items, pos
        value = {}
        for name, ftype in self.layouts[typ]:
            value[name], pos = self._read(buf, pos, ftype)
        return value, pos


# ROS 2 (humble) definitions where they differ from ROS 1, and the types only the ROS 2 firmware uses.
ROS2_LAYOUTS: dict[str, list[tuple[str, str]]] = {
    "builtin_interfaces/Time": [("sec", "int32"), ("nanosec", "uint32")],
    "std_msgs/Header": [("stamp", "builtin_interfaces/Time"), ("frame_id", "string")],
    "std_msgs/Bool": [("data", "bool")],
    "std_msgs/MultiArrayDimension": [("label", "string"), ("size", "uint32"), ("stride", "uint32")],
    "std_msgs/MultiArrayLayout": [("dim", "std_msgs/MultiArrayDimension[]"), ("data_offset", "uint32")],
    "std_msgs/Float32MultiArray": [("layout", "std_msgs/MultiArrayLayout"), ("data", "float32[]")],
    "std_msgs/UInt32MultiArray": [("layout", "std_msgs/MultiArrayLayout"), ("data", "uint32[]")],
}

ROS1 = Codec(LAYOUTS)
CDR = Codec({**LAYOUTS, **ROS2_LAYOUTS}, cdr=True)
serialize = ROS1.serialize
deserialize = ROS1.deserialize
