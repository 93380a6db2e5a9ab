"""A keyed bus end to end: ``lira-hw keys`` makes the certificates, a mock robot listens on mutual TLS,
a teacher's ``lira-hw pub`` drives it, an observer only reads, and every stranger is refused with the
reason and a non-zero exit."""

from __future__ import annotations

import contextlib
import json
import logging
import signal
import socket
import ssl
import subprocess
import sys
import threading
import time

import pytest
from conftest import commanding, free_port, wait_for
from cryptography import x509
from test_driver_node_process import ROOT, lira_hw

from lira_hw import bus, handshake, keys, tls
from lira_hw import config as config_mod
from lira_hw.cli import main
from lira_hw.errors import ConfigError


def test_certificates_state_name_role_and_the_robots_hosts(pki, capsys) -> None:
    ours = pki / "ours"
    robot = keys.identity(keys.read_certificate(ours / "rosbot.crt"))
    assert robot == keys.Identity("rosbot", "robot", ("127.0.0.1",))
    assert (ours / "alice.key").stat().st_mode & 0o777 == 0o600
    ca = keys.read_certificate(ours / "ca.crt")
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    assert keys.signed_by(keys.read_certificate(ours / "alice.crt"), ca)
    assert not keys.signed_by(keys.read_certificate(pki / "rogue" / "alice.crt"), ca)
    assert [(i.name, i.role) for i in keys.issued(ours / "ca.crt")] == [
        ("alice", "teacher"),
        ("bob", "observer"),
        ("rosbot", "robot"),
    ]
    assert main(["keys", "issue", "--dir", str(ours), "rosbot2", "--role", "robot"]) == 2
    assert main(["keys", "init", "--dir", str(ours)]) == 2  # never replaces a CA
    err = capsys.readouterr().err
    assert "needs --host" in err and "already exists" in err


def test_open_listeners_are_refused_unless_insecure(bus_config, caplog) -> None:
    exposed = bus_config.with_overrides({"bus.listen": [f"tcp/0.0.0.0:{free_port()}"]})
    with pytest.raises(ConfigError, match=r"bus\.listen.*read every sensor.*bus\.insecure"):
        bus.open_session(exposed)
    with pytest.raises(ConfigError, match=r"bus\.tls_ca"):
        bus.open_session(bus_config.with_overrides({"bus.connect": [f"tls/127.0.0.1:{free_port()}"]}))
    with caplog.at_level(logging.WARNING), bus.open_session(exposed.with_overrides({"bus.insecure": True})):
        pass
    assert "bus.insecure" in caplog.text and "drive its base" in caplog.text
    with bus.open_session(bus_config.with_overrides({"bus.listen": [f"tcp/127.0.0.2:{free_port()}"]})):
        pass  # loopback is not the network


def test_only_teachers_drive_observers_read_strangers_are_refused(pki, bus_config) -> None:
    ours, rogue = pki / "ours", pki / "rogue"
    port = free_port()
    robot_name = bus_config["robot"]["name"]
    robot = lira_hw(
        "up", "--backend", "mock", "--set", "camera.enabled=false", "--set", "gamepad.enabled=false",
        *keyed(bus_config["bus"]["port"], robot_name, ours, "rosbot", listen=f"tls/127.0.0.1:{port}"),
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )  # fmt: skip

    def laptop(
        *argv: str, who="alice", keys_dir=ours, ca_dir=None, endpoint=f"tls/127.0.0.1:{port}", unset=()
    ) -> list[str]:
        """A laptop's ``lira-hw ARGV`` as ``who``, with the ``unset`` bus keys emptied."""
        sets = keyed(free_port(), robot_name, keys_dir, who, connect=endpoint, ca_dir=ca_dir)
        return [*argv, *sets, *(a for key in unset for a in ("--set", f"bus.{key}="))]

    try:
        odoms: list = []
        assert wait_for(lambda: robot.poll() is None and _connects(laptop(who="bob")), 30)
        with bus.open_session(config_mod.load(None, laptop(who="bob")[1::2])) as watch:  # an observer
            watch.subscribe("odom", lambda m: odoms.append(m.twist.twist.linear.x))
            assert wait_for(lambda: len(odoms) > 5, 30)
            scan = run(*laptop("echo", "scan", "--json", "--count", "1", "--timeout", "30", who="bob"))
            assert scan.returncode == 0 and len(json.loads(scan.stdout)["ranges"]) == 360
            observer = run(*laptop("pub", "cmd_vel", "--linear", "0.1", "--duration", "3", who="bob"))
            assert observer.returncode == 2 and "'bob' is an observer's certificate" in observer.stderr
            seen = len(odoms)
            with commanding(watch, 0.1, 0.0):  # the observer's commands sent anyway: the robot drops them
                time.sleep(3.0)
            during = odoms[seen:]
            assert len(during) > 20 and set(during) == {0.0}
            teacher = lira_hw(*laptop("pub", "cmd_vel", "--linear", "0.1", "--duration", "30"))
            try:
                assert wait_for(lambda: odoms[-1] == pytest.approx(0.1), 30)  # the teacher drives
            finally:
                teacher.send_signal(signal.SIGINT)
                teacher.wait(timeout=10)
        scan = ("echo", "scan")
        strangers = {
            "a certificate from another CA": (laptop(*scan, keys_dir=rogue), "not signed by bus.tls_ca"),
            "a teacher certificate from another CA, our CA": (
                laptop(*scan, keys_dir=rogue, ca_dir=ours),
                "issued by another certificate authority",
            ),
            "no certificate": (laptop(*scan, unset=("tls_cert", "tls_key")), "requires a client certificate"),
            "plain tcp": (
                laptop(*scan, endpoint=f"tcp/127.0.0.1:{port}", unset=("tls_ca", "tls_cert", "tls_key")),
                f"connect to tls/127.0.0.1:{port}",
            ),
            "a host the robot's certificate does not name": (
                laptop(*scan, endpoint=f"tls/localhost:{port}"),
                "does not name localhost (it names: 127.0.0.1)",
            ),
        }
        for case, (argv, reason) in strangers.items():
            out = run(*argv)
            print(f"{case}: exit {out.returncode}: {out.stderr.strip()}")
            assert out.returncode != 0 and reason in out.stderr, case
            assert "cannot join the bus" in out.stderr and not out.stdout, case
    finally:
        robot.send_signal(signal.SIGINT)
        _, stderr = robot.communicate(timeout=10)
    assert robot.returncode == 130, stderr


def test_topics_says_the_bus_is_keyed_and_who_is_connected(pki, bus_config) -> None:
    ours = pki / "ours"
    port = free_port()
    name = bus_config["robot"]["name"]
    robot = config_mod.load(
        None, keyed(bus_config["bus"]["port"], name, ours, "rosbot", listen=f"tls/127.0.0.1:{port}")[1::2]
    )
    with bus.open_session(robot, owner=True) as session:  # the driver node's: it holds bus.listen
        session.presence("lidar")
        out = run(
            "topics", "--json", "--duration", "1",
            *keyed(free_port(), name, ours, "bob", connect=f"tls/127.0.0.1:{port}"),
        )  # fmt: skip
        assert out.returncode == 0, out.stderr
        report = json.loads(out.stdout)
        assert report["bus"] == {"keyed": True, "certificate": "bob", "peers": ["rosbot"]}
        assert report["devices"] == ["lidar"]
        assert wait_for(lambda: "bob" not in session.peers(), 10)


def test_the_access_control_follows_the_roles() -> None:
    acl = tls.access_control(
        [keys.Identity("alice", "teacher"), keys.Identity("bob", "observer"), keys.Identity("r", "robot")]
    )
    subjects = {s["id"]: s for s in acl["subjects"]}
    assert subjects["teacher"]["cert_common_names"] == ["alice"]
    assert subjects["observer"]["cert_common_names"] == ["bob"]
    rules = {r["id"]: r for r in acl["rules"]}
    observer = next(p for p in acl["policies"] if p["subjects"] == ["observer"])
    assert "put" not in rules[observer["rules"][0]]["messages"]  # an observer sends nothing in
    assert acl["default_permission"] == "deny"


def keyed(
    port: int, robot: str, keys_dir, who: str, *, listen: str = "", connect: str = "", ca_dir=None
) -> list[str]:
    """``--set`` options of a keyed bus: this machine is ``who`` with the keys in ``keys_dir`` (and the
    CA of ``ca_dir`` when given)."""
    sets = {
        "bus.port": port,
        "robot.name": robot,
        "bus.tls_ca": (ca_dir or keys_dir) / "ca.crt",
        "bus.tls_cert": keys_dir / f"{who}.crt",
        "bus.tls_key": keys_dir / f"{who}.key",
    }
    if listen:
        sets["bus.listen"] = f'["{listen}"]'
    if connect:
        sets["bus.connect"] = f'["{connect}"]'
    return [arg for key, value in sets.items() for arg in ("--set", f"{key}={value}")]


def run(*argv: str) -> subprocess.CompletedProcess:
    """``lira-hw ARGV`` to its end, output captured."""
    return subprocess.run(
        [sys.executable, "-m", "lira_hw.cli", *argv], cwd=ROOT, capture_output=True, text=True, timeout=90
    )


def _connects(argv: list[str]) -> bool:
    """True once a keyed ``lira-hw topics`` with these options joins the robot."""
    return run("topics", "--duration", "0.1", *argv).returncode == 0


# What zenoh logged (at debug) when a second dial to a robot it was already linked to was refused,
# and what it logs for a robot of another protocol version (zenoh's accept path: close INVALID).
MAX_LINKS = (
    "DEBUG zenoh_transport::unicast::establishment::open: Received a close message (reason MAX_LINKS) in "
    "response to an OpenSyn on: TransportLinkUnicast { link: Link { src: tls/127.0.0.1:58846 }"
)
VERSION = "Received a close message (reason INVALID) in response to an InitSyn on: TransportLinkUnicast {"


def test_a_refusal_after_tls_says_what_zenoh_said() -> None:
    assert "already has a link from this process" in handshake.explain(MAX_LINKS)
    version = handshake.explain(VERSION)
    assert "another zenoh protocol version" in version and "eclipse-zenoh 1." in version
    assert "version" not in handshake.explain(MAX_LINKS) and "version" not in handshake.explain("")
    assert "bus.listen" in handshake.explain("")  # nothing answered the handshake


def test_a_tls_endpoint_that_is_not_zenoh_is_named_so(pki, bus_config) -> None:
    ours = pki / "ours"
    context = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH, cafile=str(ours / "ca.crt"))
    context.load_cert_chain(ours / "rosbot.crt", ours / "rosbot.key")
    context.verify_mode = ssl.CERT_REQUIRED
    with socket.create_server(("127.0.0.1", 0)) as server:
        port = server.getsockname()[1]

        def serve() -> None:  # a TLS server with the robot's certificate that answers junk, until closed
            with contextlib.suppress(OSError):
                while True:
                    raw, _ = server.accept()
                    with contextlib.suppress(OSError), context.wrap_socket(raw, server_side=True) as c:
                        c.recv(64)
                        c.sendall(b"\x02\x00\xff\xff")

        threading.Thread(target=serve, daemon=True).start()
        out = run("echo", "scan", *keyed(free_port(), "x", ours, "alice", connect=f"tls/127.0.0.1:{port}"))
    assert out.returncode == 2, out.stderr
    assert f"TLS with 127.0.0.1:{port} works, but what answered is not zenoh" in out.stderr
    assert "version" not in out.stderr
