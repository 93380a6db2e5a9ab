"""One exception root for the project; each subclass also inherits the builtin it resembles."""

from __future__ import annotations


class LiraError(Exception):
    """Root of every error that lira-hw raises on purpose."""


class ConfigError(LiraError, ValueError):
    """A config key is unknown or its value is bad; the message names the key and the reason."""

    def __init__(self, key: str, reason: str) -> None:
        super().__init__(f"config key '{key}': {reason}")
        self.key = key
        self.reason = reason

    def __reduce__(self) -> tuple[type, tuple[str, str]]:
        # Rebuilt from key and reason, so the error survives a trip between processes.
        return (ConfigError, (self.key, self.reason))


class DriverNotAvailable(LiraError, ImportError):
    """A backend or device class cannot be imported; the message names the extra to install."""


class DeviceError(LiraError, OSError):
    """A device failed in a way the caller may recover from by reopening it."""


class DeviceTimeout(DeviceError, TimeoutError):
    """A device did not answer in time."""


class DeviceLost(DeviceError):
    """The link to a device went away (a pulled cable, a closed port); reopening may bring it back."""


class DeviceClosed(LiraError, RuntimeError):
    """A method was called on a device that was already closed."""


class ProtocolError(LiraError, ValueError):
    """Bytes or a message did not follow the expected protocol."""


class PolicyError(LiraError, ValueError):
    """A policy directory is missing, broken or was written by an incompatible version."""


class LogNotFound(LiraError, FileNotFoundError):
    """There is no MCAP log at the path given."""


class BadLog(LiraError, ValueError):
    """A file given as a log cannot be read as one: unreadable, not MCAP, cut before any message, or
    holding nothing lira-hw decodes."""


class RelearnError(LiraError, ValueError):
    """A log holds nothing to relearn from, or the logs and expert sets do not make a policy set."""


class BusError(LiraError, ConnectionError):
    """The session could not join the bus, or the bus already has the node being started."""


class CertificateError(LiraError, ValueError):
    """A certificate could not be made or read; the message says which file and why."""


class DiskFull(LiraError):
    """The disk (or the file-size limit) has no room for more: the file was finished before it."""


class ExperimentError(LiraError, RuntimeError):
    """A run of the experiment failed; the message names the run and the cause (picklable, one arg)."""
