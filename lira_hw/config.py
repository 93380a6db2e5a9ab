"""One robot config (TOML) with a default for every key.

Each section is declared once, beside the code that reads it: the core's below, every other one by
its owner through the entry-point group ``lira_hw.settings`` (as backends and commands are), with
its keys' defaults, meanings (units in brackets), choices and checks. Precedence: ``--set
section.key=value`` > ``--config FILE`` > the defaults. An unknown key or a value of the wrong type
or out of range is refused at start with a ``ConfigError`` that names the key and the reason.
``lira-hw config`` prints the effective config as TOML.
"""

from __future__ import annotations

import functools
import math
import re
import tomllib
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from types import MappingProxyType
from typing import Any

from lira_hw.errors import ConfigError
from lira_hw.gamepad_profile import PROFILES


@dataclass(frozen=True)
class Key:
    """A config key: its default, a one-line meaning, an optional check returning a reason or None,
    and, for a key that names one of a fixed set, the choices (declared here once; checked, shown in
    ``lira-hw config`` and offered to the command line by ``choices()``)."""

    default: Any
    help: str
    check: Callable[[Any], str | None] | None = None
    choices: tuple[str, ...] = ()

    def reason(self, value: Any) -> str | None:
        """Why ``value`` is refused, or None."""
        if self.choices and value not in self.choices:
            return f"must be one of {', '.join(self.choices)}"
        return self.check(value) if self.check else None

    def describe(self) -> str:
        """The help line, with the choices where the key has them."""
        return f"{self.help} ({' | '.join(self.choices)})" if self.choices else self.help


def positive(value: float) -> str | None:
    return None if value > 0 else "must be > 0"


def non_negative(value: float) -> str | None:
    return None if value >= 0 else "must be >= 0"


def unit_interval(value: float) -> str | None:
    return None if 0 <= value <= 1 else "must be in [0, 1]"


def xyz(value: list) -> str | None:
    ok = len(value) == 3 and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    return None if ok else "must be three numbers [x, y, z]"


def ros_namespace(value: str) -> str | None:
    names = value[1:].split("/")
    if value == "/" or (value.startswith("/") and all(re.fullmatch(r"[A-Za-z_]\w*", n) for n in names)):
        return None
    return "must be / or /name[/name...] (letters, digits and _)"


ENTRY_POINT_GROUP = "lira_hw.settings"  # section = "module:SECTION" ({key: Key}), declared by its owner

# The sections the core itself reads; the others (the simulator's, the scripted teacher's, a
# third-party backend's or tool's) are registered by their owners and added by ``schema()``.
CORE: dict[str, dict[str, Key]] = {
    "robot": {
        "name": Key("rosbot", "robot name: the bus keys are lira/<name>/<topic>"),
    },
    "bus": {
        "mode": Key("peer", "zenoh mode", choices=("peer", "client", "router")),
        "port": Key(7447, "loopback rendezvous port that local lira-hw processes share", positive),
        "listen": Key([], "extra endpoints to listen on, e.g. tls/0.0.0.0:7448 to teach from a laptop"),
        "connect": Key([], "endpoints to connect to (another robot, a laptop, a zenoh router)"),
        "multicast_scouting": Key(
            False, "find peers on the LAN by multicast (off: nothing outside reaches us)"
        ),
        "shared_memory": Key(False, "zenoh shared-memory transport for large local payloads"),
        "tls_ca": Key("", "keyed bus: the certificate authority (lira-hw keys init); tls/ endpoints need it"),
        "tls_cert": Key("", "keyed bus: this machine's certificate (lira-hw keys issue)"),
        "tls_key": Key("", "keyed bus: the private key of tls_cert"),
        "insecure": Key(False, "allow a non-loopback listen endpoint without TLS (anyone may drive)"),
        "simulated": Key(False, "this process runs on simulated time: no hardware driver obeys its commands"),
        "ros2": Key(
            False, "ROS 2 mode: topics, attachments and graph tokens as rmw_zenoh's, instead of lira/<robot>/"
        ),
        "ros2_domain": Key(0, "ROS 2 mode: the ROS_DOMAIN_ID", non_negative),
        "ros2_namespace": Key(
            "/", "ROS 2 mode: namespace of the topics and nodes, e.g. /robot1", ros_namespace
        ),
        "ros2_distro": Key(
            "jazzy",
            "ROS 2 mode: the ROS side's distribution (humble has no type hashes)",
            choices=("humble", "jazzy", "kilted", "lyrical", "rolling"),
        ),
    },
    "base": {
        "enabled": Key(True, "open the base"),
        "port": Key("/dev/ttyROSBOT", "serial port of the ROSbot's CORE2 board"),
        "firmware": Key(
            "auto",
            "CORE2 firmware: ROS 1 (rosserial) or ROS 2 (micro-ROS, as ROSbot 2R / 2 PRO ship); auto asks",
            choices=("auto", "rosserial", "micro-ros"),
        ),
        "baudrate": Key(
            0, "serial baud rate; 0: the firmware's (rosserial 525000, micro-ROS 576000)", non_negative
        ),
        "wheel_radius": Key(0.0425, "micro-ROS: wheel radius [m] (Husarion's rosbot_ros)", positive),
        "track": Key(0.186 * 1.45, "micro-ROS: effective skid-steer track [m] (0.186 x 1.45)", positive),
        "max_linear": Key(0.20, "linear velocity limit [m/s]", positive),
        "max_angular": Key(math.radians(210.0), "angular velocity limit [rad/s]", positive),
        "cmd_timeout": Key(0.5, "stop when no cmd_vel came for this long [s]", positive),
        "sync_timeout": Key(
            5.0, "renegotiate rosserial topics when the firmware asked no time for this long [s]", positive
        ),
        "rate": Key(20.0, "odometry and battery publish rate [Hz]", positive),
    },
    "lidar": {
        "enabled": Key(True, "open the lidar"),
        "port": Key("/dev/ttyRPLIDAR", "serial port of the RPLiDAR"),
        "baudrate": Key(115200, "115200 for A1/A2M8, 256000 for A2M12/A3", positive),
        "model": Key("auto", "RPLiDAR model; auto asks the device", choices=("auto", "a1", "a2", "a3")),
        "mode": Key("standard", "scan mode", choices=("standard", "express", "dense")),
        "range_max": Key(12.0, "longest valid range [m]", positive),
        "beams": Key(360, "evenly spaced angles per revolution (a bin with no sample is inf)", positive),
        "pwm": Key(660, "motor PWM for A2/A3 (SET_MOTOR_PWM, 0-1023)", positive),
        "mount_yaw_deg": Key(0.0, "yaw of the lidar's 0 degree mark relative to straight ahead [deg]"),
        "mount_xyz": Key(
            [0.0, 0.0, 0.26], "where the lidar sits in base_link [m] (the laser frame in tf)", xyz
        ),
        "timeout": Key(1.0, "restart the scan when no valid sample came for this long [s]", positive),
    },
    "camera": {
        "enabled": Key(True, "open the camera"),
        "source": Key("0", "V4L2 index, device path, or any OpenCV source such as a video file"),
        "width": Key(640, "capture width [px]", positive),
        "height": Key(480, "capture height [px]", positive),
        "rate": Key(30.0, "capture rate [Hz]", positive),
        "jpeg_quality": Key(
            85, "JPEG quality of the full-size frame when the camera sends no MJPEG", positive
        ),
        "mount_xyz": Key(
            [0.10, 0.0, 0.20], "where the camera sits in base_link [m] (the camera frame in tf)", xyz
        ),
        "mount_pitch_deg": Key(40.0, "downward tilt of the camera [deg]"),
    },
    "gamepad": {
        "enabled": Key(True, "open the gamepad"),
        "profile": Key("f710-d", "button and axis layout", choices=tuple(PROFILES)),
        "index": Key(0, "joystick index", non_negative),
        "deadzone": Key(0.05, "stick deadzone", unit_interval),
        "timeout": Key(
            0.5, "no event for this long while a button is held means no human input [s]", positive
        ),
        "rate": Key(20.0, "Joy publish rate [Hz]", positive),
    },
    "observation": {
        "lidar_beams": Key(130, "beams in the policy's view of the scan", positive),
        "lidar_fov_deg": Key(130.0, "field of view of the policy's scan, centred ahead [deg]", positive),
        "lidar_range_max": Key(3.0, "ranges are clipped to this in the policy's view [m]", positive),
        "image_size": Key(32, "side of the policy's square grayscale image [px]", positive),
    },
    "learning": {
        "theta": Key(0.2, "a policy is confident where its normalised variance is below this", unit_interval),
        "max_points": Key(2000, "cap on the novice's data size", positive),
        "novice_lengthscale_cap": Key(
            3.0, "cap on the novice's lengthscales, in units of each latent's spread (0: none)", non_negative
        ),
        "novice_lengthscales": Key(
            "spread",
            "the novice's lengthscales: the experts' fitted ones capped at novice_lengthscale_cap "
            "spreads of each latent (experts), or that many spreads each (spread)",
            choices=("experts", "spread"),
        ),
        "novice_noise": Key(
            0.0,
            "above 0: the novice's noise variance is this share of its signal variance (0: the "
            "experts' mean, as the paper)",
            non_negative,
        ),
        "expert_lengthscale_cap": Key(
            2.0,
            "cap on each expert's fitted lengthscales, in units of each latent's spread (0: none)",
            non_negative,
        ),
        "expert_confidence_cap": Key(
            0.0,
            "above 0: each expert's confidence is the variance of its data at lengthscales capped at "
            "this many latent spreads, its action at its fitted ones (0: both at its fitted ones)",
            non_negative,
        ),
        "novice_confidence_cap": Key(
            0.0,
            "above 0: the novice's confidence is the variance of a second GP whose lengthscales are "
            "capped at this many latent spreads (0: its mean's own GP, as the paper)",
            non_negative,
        ),
        "doubt_lengthscale_cap": Key(
            0.0,
            "above 0: each policy also learns where the person's labels showed it wrong (its doubt), "
            "at its lengthscales capped at this many latent spreads (0: the variance alone, as the paper)",
            non_negative,
        ),
        "doubt_policies": Key(
            "all",
            "which policies learn a doubt when doubt_lengthscale_cap is above 0",
            choices=("all", "novice"),
        ),
        "risk_horizon": Key(
            0.0,
            "above 0: the novice also doubts the views it drove within this many seconds before the "
            "person stepped in unasked (ThriftyDAgger's risk; 0: off, as the paper)",
            non_negative,
        ),
        "risk_policies": Key(
            "novice",
            "whose doubt the risk teaches: the novice's, or also each expert's for the ticks LIRA "
            "followed it",
            choices=("novice", "all"),
        ),
        "risk_lengthscale_cap": Key(
            0.0,
            "how far one takeover's risk carries, in spreads of each latent (0: as far as the "
            "novice's labels do)",
            non_negative,
        ),
        "slowdown": Key(0.3, "command scale while the robot asks the human", unit_interval),
        "agree_tol": Key(
            0.25, "experts agree when their actions differ by less than this (normalised)", positive
        ),
        "dominance": Key(
            0.5,
            "one expert is 'far more confident' when its s is below this times the others' "
            "(and theirs are above this times theta)",
            unit_interval,
        ),
        "encoder_epochs": Key(
            150, "passes over the demonstrations when an expert's autoencoder is trained", positive
        ),
        "latent_squash": Key(
            True, "end each encoder in tanh, so latents stay in [-1, 1] (false: unbounded, never saturated)"
        ),
        "lidar_latent": Key(8, "latent size of the LiDAR autoencoder", positive),
        "camera_latent": Key(8, "latent size of the camera autoencoder", positive),
        "seed": Key(0, "seed for encoder training and GP fitting", non_negative),
    },
    "teach": {
        "rate": Key(5.0, "decision rate [Hz]", positive),
        "strategy": Key(
            "lira", "what decides when the novice is unsure", choices=("lira", "no-expert", "averaging")
        ),
        "stale_after": Key(0.5, "never drive on a sensor older than this [s]", positive),
        "policies": Key("policies", "directory of the policy set"),
        "clock": Key(
            "auto",
            "tick on the sim's clock topic, the wall clock, or (auto) the wall's until a clock comes",
            choices=("auto", "sim", "wall"),
        ),
        "autosave": Key(
            60.0,
            "with teach --save: also save the novice this often [s] and after each human correction "
            "(0: only after corrections and on exit)",
            non_negative,
        ),
    },
    "record": {
        "compression": Key("lz4", "chunk compression", choices=("lz4", "zstd", "none")),
        "chunk_size": Key(1 << 20, "chunk size [bytes]", positive),
        "dir": Key("logs", "directory for recordings"),
        "chunk_time": Key(1.0, "close a chunk at least this often (bounds what a crash loses) [s]", positive),
        "queue_size": Key(2000, "messages waiting for the writer before new ones are dropped", positive),
        "split_size": Key(0.0, "start a new numbered file after this many MB (0: never)", non_negative),
        "split_time": Key(0.0, "start a new numbered file after this many seconds (0: never)", non_negative),
    },
}


@functools.cache
def schema() -> Mapping[str, Mapping[str, Key]]:
    """Every section's keys: the core's, then each registered one's (by section name)."""
    sections: dict[str, Mapping[str, Key]] = dict(CORE)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in sections:
            raise ConfigError(ep.name, f"section declared twice (again by {ep.value})")
        try:
            sections[ep.name] = ep.load()
        except ImportError as exc:
            raise ConfigError(ep.name, f"its declaration {ep.value} cannot be imported: {exc}") from None
    return MappingProxyType(sections)


def default(dotted: str) -> Any:
    """The default of ``section.key``, for a constructor's keyword default (declared once, here)."""
    section, key = _split(dotted)
    return schema()[section][key].default


class Config(Mapping[str, Mapping[str, Any]]):
    """The effective config: ``config["base"]["port"]`` or ``config.get("base.port")``; read-only."""

    def __init__(self, sections: Mapping[str, Mapping[str, Any]]) -> None:
        self._sections = {name: MappingProxyType(dict(values)) for name, values in sections.items()}

    def __getitem__(self, section: str) -> Mapping[str, Any]:
        return self._sections[section]

    def __iter__(self):  # type: ignore[override]
        return iter(self._sections)

    def __len__(self) -> int:
        return len(self._sections)

    def get(self, dotted: str, default: Any = None) -> Any:  # type: ignore[override]
        section, _, key = dotted.partition(".")
        return self._sections.get(section, {}).get(key, default)

    def with_overrides(self, overrides: Mapping[str, Any]) -> Config:
        """A copy with ``{"section.key": value}`` applied and checked."""
        sections = {name: dict(values) for name, values in self._sections.items()}
        for dotted, value in overrides.items():
            section, key = _split(dotted)
            sections[section][key] = _checked(f"{section}.{key}", value)
        return Config(sections)

    def to_toml(self) -> str:
        """The config as TOML, with each key's meaning as a comment."""
        lines: list[str] = []
        for section, values in self._sections.items():
            lines.append(f"[{section}]")
            for key, value in values.items():
                lines.append(f"{key} = {_toml_value(value)}  # {schema()[section][key].describe()}")
            lines.append("")
        return "\n".join(lines)


def defaults() -> Config:
    """The config with every key at its default."""
    return Config({s: {k: key.default for k, key in keys.items()} for s, keys in schema().items()})


def load(path: str | Path | None = None, overrides: Iterable[str] = ()) -> Config:
    """Defaults, then the TOML file at ``path``, then ``section.key=value`` strings; all checked."""
    config = defaults()
    if path is not None:
        try:
            data = tomllib.loads(Path(path).read_text())
        except OSError as exc:
            raise ConfigError("--config", f"cannot read {path}: {exc.strerror}") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError("--config", f"{path} is not valid TOML: {exc}") from None
        flat: dict[str, Any] = {}
        for section, values in data.items():
            if not isinstance(values, dict):
                raise ConfigError(section, "must be a [section] table")
            flat.update({f"{section}.{key}": value for key, value in values.items()})
        try:
            config = config.with_overrides(flat)
        except ConfigError as exc:
            raise ConfigError(exc.key, f"{exc.reason} (in {path})") from None
    return config.with_overrides(dict(parse_override(text) for text in overrides))


def choices(dotted: str) -> tuple[str, ...]:
    """The values ``section.key`` may take (for a command line's ``choices=``); () for a free key."""
    section, key = _split(dotted)
    return schema()[section][key].choices


def parse_override(text: str) -> tuple[str, Any]:
    """``"base.cmd_timeout=0.3"`` -> ``("base.cmd_timeout", 0.3)``; a value that is not TOML is a string."""
    dotted, sep, raw = text.partition("=")
    if not sep:
        raise ConfigError(text, "an override must look like section.key=value")
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return dotted.strip(), value


def _split(dotted: str) -> tuple[str, str]:
    section, _, key = dotted.partition(".")
    sections = schema()
    if section not in sections:
        raise ConfigError(dotted, f"unknown section {section!r}; known: {', '.join(sections)}")
    if key not in sections[section]:
        raise ConfigError(dotted, f"unknown key; [{section}] has {', '.join(sections[section])}")
    return section, key


def _checked(dotted: str, value: Any) -> Any:
    section, key = _split(dotted)
    spec = schema()[section][key]
    expected = type(spec.default)
    if expected is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if expected is str and isinstance(value, int) and not isinstance(value, bool):
        value = str(value)  # a camera index written as a number
    if not isinstance(value, expected) or (expected is int and isinstance(value, bool)):
        raise ConfigError(dotted, f"must be {expected.__name__}, got {type(value).__name__} {value!r}")
    reason = spec.reason(value)
    if reason:
        raise ConfigError(dotted, f"{reason}, got {value!r}")
    return value


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)
