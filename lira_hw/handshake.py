"""Why zenoh refused a session whose link worked: zenoh's own words, asked of a one-off session.

zenoh's error on a refused connection says only ``Timeout!``; the reason (the other side closed the
handshake saying why, or did not answer it at all) is in its debug log, which goes to stdout. So a
child process (``lira_hw.handshake_child``) opens one client session to the endpoint with that log
on, and ``why`` reads it. Only
a close ``INVALID`` in answer to the first handshake message is read as another zenoh protocol
version: that is the reason zenoh gives for one.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from collections.abc import Mapping
from typing import Any

PROBE_TIMEOUT = 15.0  # [s] for the child: its imports, plus zenoh's connect timeout
_CLOSED = re.compile(r"close message \(reason (\w+)\) in response to an? (\w+)")
_UNABLE = re.compile(r"Unable to connect to configured peer \S+! (.*)")
NOT_ZENOH = "is this the robot's bus.listen endpoint?"
REASONS = {
    "INVALID": "the robot's zenoh rejected this one's handshake: it speaks another zenoh protocol version",
    "MAX_LINKS": "the robot already has a link from this process's zenoh session and refused a second one",
    "MAX_SESSIONS": "the robot's zenoh takes no more sessions (transport/unicast/max_sessions)",
    "UNSUPPORTED": "the robot's zenoh does not support what this one asked for (transport options)",
    "EXPIRED": "the robot's zenoh closed the session: its lease expired",
}


def why(bus: Mapping[str, Any], endpoint: str) -> str:
    """What zenoh says when a client session to ``endpoint`` is opened with the keys of ``[bus]``."""
    keys = {k: bus[k] for k in ("tls_ca", "tls_cert", "tls_key")}
    try:
        out = subprocess.run(
            [sys.executable, "-m", "lira_hw.handshake_child", endpoint, json.dumps(keys)],
            capture_output=True,
            text=True,
            timeout=PROBE_TIMEOUT,
        ).stdout
    except subprocess.TimeoutExpired:
        return "zenoh's handshake did not end"
    return explain(out)


def explain(log: str) -> str:
    """The reason in zenoh's debug log of a refused session, as people read it."""
    if "OPEN OK" in log:
        return "a fresh session from this machine gets in now: the robot was restarting, or busy; try again"
    closed = _CLOSED.search(log)
    if closed:
        reason, step = closed.groups()
        text = REASONS.get(reason, f"the robot's zenoh closed the handshake (reason {reason})")
        if reason == "INVALID" and step != "InitSyn":
            text = f"the robot's zenoh found this one's {step} invalid"
        return f"{text}; this process runs eclipse-zenoh {_version()}"
    unable = _UNABLE.findall(log)
    if unable:
        words = unable[-1].split(" at /")[0]
        if "Decode error" in words:
            return f"what answered is not zenoh (zenoh could not decode it): {NOT_ZENOH}"
        if "Timeout" not in words and "timed out" not in words.lower():
            return f"zenoh says: {words}"
    return f"nothing answered zenoh's handshake: {NOT_ZENOH}"


def _version() -> str:
    from importlib.metadata import version

    return version("eclipse-zenoh")
