"""PygameGamepad: raw joystick events in ROS ``joy`` convention, named by a profile, safe on link loss.

Axes are negated from pygame's (stick forward and left are +1, as ROS ``joy``), hats are appended as
two axes each (left and up +1). The pad is hot-plugged (JOYDEVICEADDED/REMOVED). Safety, after the
known teleop hazards: a disconnected pad, or one that sent no event for ``timeout`` s while a button
is held, reads as nothing held; a stick reads 0 until it was once seen centred (pads that report
0.99 until first moved), and a button already held when the pad appears must be released first.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import replace
from typing import Any

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import pygame

from lira_hw.config import Config
from lira_hw.gamepad_profile import GamepadProfile, get_profile
from lira_hw.interfaces import Clock, Gamepad, GamepadState, wall_clock

JOY_EVENTS = (
    pygame.JOYAXISMOTION,
    pygame.JOYBUTTONDOWN,
    pygame.JOYBUTTONUP,
    pygame.JOYHATMOTION,
    pygame.JOYDEVICEADDED,
    pygame.JOYDEVICEREMOVED,
)


class PygameGamepad(Gamepad):
    """The first gamepad pygame sees (``index`` at start), decoded with a ``GamepadProfile``."""

    def __init__(
        self,
        profile: str | GamepadProfile = "f710-d",
        *,
        index: int = 0,
        deadzone: float | None = None,
        timeout: float = 0.5,
        joystick_factory: Callable[[int], Any] | None = None,
        clock: Clock = wall_clock,
    ) -> None:
        base = get_profile(profile) if isinstance(profile, str) else profile
        self.profile = base if deadzone is None else replace(base, deadzone=deadzone)
        self.index = index
        self.timeout = timeout
        self._factory = joystick_factory or pygame.joystick.Joystick
        self.name = ""
        self._joystick: Any = None
        self._instance: int | None = None
        self._axes: list[float] = []
        self._buttons: list[int] = []
        self._n_axes = 0
        self._centred: set[int] = set()
        self._ignored: set[int] = set()
        self._last_event = 0.0
        super().__init__(clock=clock)

    @classmethod
    def from_config(cls, config: Config, **kwargs: Any) -> PygameGamepad:
        """The gamepad of the ``[gamepad]`` section."""
        g = config["gamepad"]
        options = {
            "profile": g["profile"],
            "index": g["index"],
            "deadzone": g["deadzone"],
            "timeout": g["timeout"],
        }
        return cls(**{**options, **kwargs})

    @property
    def connected(self) -> bool:
        """True while a pad is attached."""
        return self._joystick is not None

    def _open(self) -> None:
        pygame.display.init()
        pygame.joystick.init()
        pygame.event.clear(JOY_EVENTS)
        if pygame.joystick.get_count() > self.index:
            self._attach(self.index)

    def _close(self) -> None:
        self._detach()

    def _attach(self, device_index: int) -> None:
        if self._joystick is not None:
            return
        js = self._factory(device_index)
        js.init()
        self._joystick, self._instance, self.name = js, js.get_instance_id(), js.get_name()
        self._n_axes = js.get_numaxes()
        self._axes = [-js.get_axis(i) for i in range(self._n_axes)]
        for h in range(js.get_numhats()):
            x, y = js.get_hat(h)
            self._axes += [-float(x), float(y)]
        self._buttons = [int(js.get_button(i)) for i in range(js.get_numbuttons())]
        self._centred = {i for i in self._sticks() if i < len(self._axes) and self._axes[i] == 0.0}
        self._ignored = {i for i, b in enumerate(self._buttons) if b}
        self._last_event = self.clock()

    def _detach(self) -> None:
        self._joystick = self._instance = None
        self._axes, self._buttons = [], []

    def _sticks(self) -> tuple[int, ...]:
        return (self.profile.axis_linear, self.profile.axis_angular)

    def _handle(self, ev: pygame.event.Event) -> None:
        if ev.type == pygame.JOYDEVICEADDED:
            self._attach(ev.device_index)
            return
        if getattr(ev, "instance_id", None) != self._instance or self._instance is None:
            return
        self._last_event = self.clock()
        if ev.type == pygame.JOYDEVICEREMOVED:
            self._detach()
        elif ev.type == pygame.JOYAXISMOTION and ev.axis < len(self._axes):
            self._axes[ev.axis] = -float(ev.value)
            if abs(ev.value) <= self.profile.deadzone:
                self._centred.add(ev.axis)
        elif ev.type in (pygame.JOYBUTTONDOWN, pygame.JOYBUTTONUP) and ev.button < len(self._buttons):
            self._buttons[ev.button] = int(ev.type == pygame.JOYBUTTONDOWN)
            if ev.type == pygame.JOYBUTTONUP:
                self._ignored.discard(ev.button)
        elif ev.type == pygame.JOYHATMOTION:
            i = self._n_axes + 2 * ev.hat
            if i + 1 < len(self._axes):
                self._axes[i], self._axes[i + 1] = -float(ev.value[0]), float(ev.value[1])

    def _read(self) -> GamepadState:
        for ev in pygame.event.get():  # all of them: get(types) would fetch type by type, out of order
            if ev.type in JOY_EVENTS:
                self._handle(ev)
        now = self.clock()
        if self._joystick is None:
            return GamepadState(stamp=now, connected=False)
        buttons = tuple(0 if i in self._ignored else b for i, b in enumerate(self._buttons))
        if any(buttons) and now - self._last_event > self.timeout:
            return GamepadState(stamp=now, connected=False)  # a held button and silence: link lost
        axes = list(self._axes)
        for i in self._sticks():
            if i < len(axes) and i not in self._centred:
                axes[i] = 0.0
        return self.profile.decode(tuple(axes), buttons, now)
