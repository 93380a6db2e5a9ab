"""The mock backend (records, can be driven, disconnects) and gamepad profile round trips."""

from __future__ import annotations

import itertools
import math

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from lira_hw import config as config_mod
from lira_hw.backends import open_device
from lira_hw.errors import ConfigError, DeviceClosed, DeviceTimeout
from lira_hw.gamepad_profile import PROFILES, apply_deadzone, get_profile
from lira_hw.interfaces import Frame, GamepadState, Scan, Twist
from lira_hw.mock import MockBase, MockCamera, MockGamepad, MockLidar


class FakeClock:
    """A clock a test moves by hand."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_mock_base_records_clips_and_integrates() -> None:
    clock = FakeClock()
    with MockBase(clock=clock, watchdog_thread=False, max_linear=0.2, max_angular=1.0) as base:
        assert base.drive(0.5, -3.0) == Twist(0.2, -1.0)  # clipped to the limits
        assert base.drive(float("nan"), 0.5) == Twist(0.0, 0.5)  # non-finite means stop that axis
        base.drive(0.1, 0.0)
        clock.t += 2.0
        odom = base.odometry()
        assert odom.x == pytest.approx(0.2) and odom.linear == 0.1
        assert [c.twist for c in base.commands] == [Twist(0.2, -1.0), Twist(0.0, 0.5), Twist(0.1, 0.0)]
        assert [c.time for c in base.commands] == [100.0, 100.0, 100.0]
        assert base.battery() == 12.1
        base.indicate(True)
        assert base.indications == [True]
    assert base.last == Twist() and base.closed  # closing leaves it stopped
    with pytest.raises(DeviceClosed):
        base.drive(0.1, 0.0)


def test_mock_base_watchdog_stops_after_cmd_timeout() -> None:
    clock = FakeClock()
    with MockBase(clock=clock, watchdog_thread=False, cmd_timeout=0.5) as base:
        base.drive(0.1, 0.2)
        clock.t += 0.4
        assert not base.watchdog() and base.last == Twist(0.1, 0.2)
        clock.t += 0.2
        assert base.watchdog() and base.last == Twist()
        assert not base.watchdog()  # already stopped: nothing more sent
        assert len(base.commands) == 2


def test_mock_base_from_config_takes_the_real_limits() -> None:
    config = config_mod.load(None, ["base.max_linear=0.1", "base.cmd_timeout=0.25"])
    with open_device("mock", "base", config, watchdog_thread=False) as base:
        assert isinstance(base, MockBase)
        assert (base.max_linear, base.cmd_timeout) == (0.1, 0.25)


def test_mock_lidar_and_camera_return_fed_readings_then_time_out() -> None:
    scan = Scan(1.0, -1.0, 0.5, np.array([1.0, np.inf, 2.0, 3.0, 4.0], np.float32))
    with MockLidar(synthetic=False) as lidar:
        lidar.feed(scan)
        assert lidar.read(timeout=0.1) is scan
        with pytest.raises(DeviceTimeout):
            lidar.read(timeout=0.01)
    frame = Frame(1.0, np.zeros((4, 4), np.uint8))
    with MockCamera(synthetic=False) as camera:
        camera.feed(frame)
        assert camera.read(timeout=0.1) is frame
        with pytest.raises(DeviceTimeout):
            camera.read(timeout=0.01)
    with pytest.raises(DeviceClosed):
        lidar.read()


def test_mock_synthetic_readings_have_the_configured_shape() -> None:
    with MockLidar(beams=90, rate=1000.0) as lidar:
        scan = lidar.read()
        assert len(scan.ranges) == 90 and np.all(np.isfinite(scan.ranges))
        assert scan.angles[0] == pytest.approx(-math.pi)
    config = config_mod.load(None, ["camera.width=64", "camera.height=48", "camera.rate=1000"])
    with open_device("mock", "camera", config) as camera:
        frames = [camera.read() for _ in range(camera.cycle + 1)]
    assert all(f.image.shape == (48, 64) and f.encoding == "mono8" for f in frames)  # the JPEG's grey
    colour = cv2.imdecode(np.frombuffer(frames[0].jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert colour.shape == (48, 64, 3)
    assert frames[-1].jpeg is frames[0].jpeg and frames[1].jpeg != frames[0].jpeg  # pre-encoded, cycled
    assert all(b.stamp >= a.stamp for a, b in itertools.pairwise(frames))


def test_mock_gamepad_press_move_disconnect() -> None:
    with MockGamepad() as pad:
        assert not pad.read().active
        pad.press("deadman")
        pad.move(0.5, -2.0)
        state = pad.read()
        assert state.deadman and state.active and (state.linear, state.angular) == (0.5, -1.0)
        pad.disconnect()
        gone = pad.read()
        assert not gone.connected and not gone.deadman and not gone.active
        pad.connect()
        assert pad.read().active
        pad.release("deadman")
        assert not pad.read().active
        with pytest.raises(ValueError, match="unknown button 'red'"):
            pad.press("red")


stick = st.one_of(st.just(0.0), st.floats(-1.0, 1.0).filter(lambda v: abs(v) > 1e-6))


@given(
    profile=st.sampled_from(sorted(PROFILES)),
    linear=stick,
    angular=stick,
    deadman=st.booleans(),
    long_term=st.booleans(),
)
def test_gamepad_profile_encode_decode_round_trip(
    profile: str, linear: float, angular: float, deadman: bool, long_term: bool
) -> None:
    p = get_profile(profile)
    state = GamepadState(0.0, linear, angular, deadman, long_term)
    axes, buttons = p.encode(state)
    assert (len(axes), len(buttons)) == (p.n_axes, p.n_buttons)
    back = p.decode(axes, buttons, stamp=1.0)
    assert back.linear == pytest.approx(linear, abs=1e-9) and back.angular == pytest.approx(angular, abs=1e-9)
    assert (back.deadman, back.long_term, back.connected) == (deadman, long_term, True)


def test_gamepad_profile_disconnected_short_and_unknown() -> None:
    p = get_profile("f710-d")
    assert p.encode(GamepadState(0.0, 0.5, 0.0, True, connected=False)) == ((), ())
    assert not p.decode((), (), 0.0).connected
    short = p.decode((0.3,), (1,), 0.0)  # fewer axes than the profile names: missing read as rest
    assert short.deadman and short.linear == 0.0
    assert apply_deadzone(0.04, 0.05) == 0.0 and apply_deadzone(1.0, 0.05) == 1.0
    with pytest.raises(ConfigError, match="unknown profile 'ps9'"):
        get_profile("ps9")
