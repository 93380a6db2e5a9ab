"""PygameGamepad: posted pygame joystick events become the right named state.

Only the physical device is faked, at the narrowest seam: a joystick object for pygame's
JOYDEVICEADDED (there is no pad on the test machine); every input arrives as a real pygame event.
"""

from __future__ import annotations

import pygame
import pytest

from drivers.emulators.joystick import FakeJoystick
from drivers.gamepad import PygameGamepad
from lira_hw.config import defaults
from lira_hw.gamepad_profile import apply_deadzone


class Clock:
    """A clock the test moves by hand, for the stale-input timeout."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def post(kind: int, **fields) -> None:
    pygame.event.post(pygame.event.Event(kind, **fields))


@pytest.fixture
def clock():
    return Clock()


@pytest.fixture
def pad(clock):
    config = defaults().with_overrides({"gamepad.profile": "f710-d", "gamepad.timeout": 0.5})
    with PygameGamepad.from_config(config, joystick_factory=FakeJoystick, clock=clock) as gp:
        yield gp


def test_axis_and_button_events_become_named_state(pad):
    assert not pad.read().connected
    post(pygame.JOYDEVICEADDED, device_index=0)
    assert pad.read().connected and pad.name == "Logitech Gamepad F710"
    post(pygame.JOYAXISMOTION, instance_id=7, axis=1, value=-0.8)  # pygame: stick pushed forward
    post(pygame.JOYAXISMOTION, instance_id=7, axis=0, value=0.5)  # pygame: stick to the right
    post(pygame.JOYBUTTONDOWN, instance_id=7, button=0)  # X, blue
    state = pad.read()
    assert state.deadman and not state.long_term and state.active
    assert state.linear == pytest.approx(apply_deadzone(0.8, 0.05))  # forward is +
    assert state.angular == pytest.approx(apply_deadzone(-0.5, 0.05))  # right is -
    assert state.axes[:2] == (-0.5, 0.8) and state.buttons[0] == 1 and len(state.axes) == 6
    post(pygame.JOYBUTTONDOWN, instance_id=7, button=1)  # A, green
    post(pygame.JOYBUTTONUP, instance_id=7, button=0)
    post(pygame.JOYHATMOTION, instance_id=7, hat=0, value=(-1, 1))  # D-pad left and up
    state = pad.read()
    assert state.long_term and not state.deadman and state.axes[4:] == (1.0, 1.0)


def test_deadzone_and_events_of_other_pads(pad):
    post(pygame.JOYDEVICEADDED, device_index=0)
    post(pygame.JOYAXISMOTION, instance_id=7, axis=1, value=-0.04)
    post(pygame.JOYAXISMOTION, instance_id=3, axis=1, value=-1.0)  # another joystick
    post(pygame.JOYBUTTONDOWN, instance_id=3, button=0)
    state = pad.read()
    assert state.linear == 0.0 and not state.deadman


def test_unplug_and_replug(pad):
    post(pygame.JOYDEVICEADDED, device_index=0)
    post(pygame.JOYBUTTONDOWN, instance_id=7, button=0)
    assert pad.read().deadman
    post(pygame.JOYDEVICEREMOVED, instance_id=7)
    state = pad.read()
    assert not state.connected and not state.deadman and not state.active
    post(pygame.JOYDEVICEADDED, device_index=0)
    assert pad.read().connected and not pad.read().deadman


def test_silence_while_a_button_is_held_reads_as_no_input(pad, clock):
    post(pygame.JOYDEVICEADDED, device_index=0)
    post(pygame.JOYAXISMOTION, instance_id=7, axis=1, value=-1.0)
    post(pygame.JOYBUTTONDOWN, instance_id=7, button=0)
    assert pad.read().active
    clock.t += 0.4
    assert pad.read().active
    clock.t += 0.2  # 0.6 s without an event, deadman held: the radio link may be gone
    state = pad.read()
    assert not state.connected and not state.deadman and not state.active
    post(pygame.JOYAXISMOTION, instance_id=7, axis=1, value=-0.9)
    assert pad.read().active


def test_input_held_when_the_pad_appears_is_ignored_until_released(clock):
    factory = lambda i: FakeJoystick(i, axes=(0.0, -0.99, 0.0, 0.0), buttons={0})  # noqa: E731
    with PygameGamepad("f710-d", joystick_factory=factory, clock=clock) as pad:
        post(pygame.JOYDEVICEADDED, device_index=0)
        state = pad.read()
        assert state.connected and not state.deadman and state.linear == 0.0
        post(pygame.JOYBUTTONUP, instance_id=7, button=0)
        post(pygame.JOYBUTTONDOWN, instance_id=7, button=0)
        post(pygame.JOYAXISMOTION, instance_id=7, axis=1, value=0.0)
        post(pygame.JOYAXISMOTION, instance_id=7, axis=1, value=-0.6)
        state = pad.read()
        assert state.deadman and state.linear == pytest.approx(apply_deadzone(0.6, 0.05))


def test_xbox_profile_names_other_indices(clock):
    with PygameGamepad("xbox", joystick_factory=FakeJoystick, clock=clock) as pad:
        post(pygame.JOYDEVICEADDED, device_index=0)
        post(pygame.JOYBUTTONDOWN, instance_id=7, button=2)  # X is 2 under xpad
        post(pygame.JOYBUTTONDOWN, instance_id=7, button=0)  # A
        state = pad.read()
        assert state.deadman and state.long_term
