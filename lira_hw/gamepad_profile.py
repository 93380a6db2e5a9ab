"""Gamepad profiles: which raw axis and button is which named control, for each pad and mode.

The mapping is data, not code (a Logitech F710 in D mode numbers its buttons unlike the same pad in X
mode). ``Joy`` messages on the bus carry raw axes and buttons; consumers name them with a profile.
Axis values follow ROS ``joy``: stick forward and stick left are +1.
"""

from __future__ import annotations

from dataclasses import dataclass

from lira_hw.errors import ConfigError
from lira_hw.interfaces import GamepadState


@dataclass(frozen=True)
class GamepadProfile:
    """Raw indices of the controls LIRA uses, and the number of axes and buttons the pad reports."""

    name: str
    n_axes: int
    n_buttons: int
    axis_linear: int
    axis_angular: int
    button_deadman: int
    button_long_term: int
    deadzone: float = 0.05

    def decode(self, axes: tuple[float, ...], buttons: tuple[int, ...], stamp: float) -> GamepadState:
        """Name raw Joy values; short or missing arrays read as nothing held."""

        def axis(i: int) -> float:
            return apply_deadzone(float(axes[i]), self.deadzone) if i < len(axes) else 0.0

        def button(i: int) -> bool:
            return i < len(buttons) and bool(buttons[i])

        return GamepadState(
            stamp=stamp,
            linear=axis(self.axis_linear),
            angular=axis(self.axis_angular),
            deadman=button(self.button_deadman),
            long_term=button(self.button_long_term),
            connected=bool(axes or buttons),
            axes=tuple(float(a) for a in axes),
            buttons=tuple(int(b) for b in buttons),
        )

    def encode(self, state: GamepadState) -> tuple[tuple[float, ...], tuple[int, ...]]:
        """Raw Joy values that ``decode`` turns back into ``state`` (for simulated pads)."""
        if not state.connected:
            return (), ()
        axes = [0.0] * self.n_axes
        buttons = [0] * self.n_buttons
        axes[self.axis_linear] = undo_deadzone(state.linear, self.deadzone)
        axes[self.axis_angular] = undo_deadzone(state.angular, self.deadzone)
        buttons[self.button_deadman] = int(state.deadman)
        buttons[self.button_long_term] = int(state.long_term)
        return tuple(axes), tuple(buttons)


def apply_deadzone(value: float, deadzone: float) -> float:
    """ROS joy's smooth deadzone: 0 inside it, rescaled outside so the output still spans [-1, 1]."""
    value = max(-1.0, min(1.0, value))
    if abs(value) <= deadzone:
        return 0.0
    return (abs(value) - deadzone) / (1.0 - deadzone) * (1.0 if value > 0 else -1.0)


def undo_deadzone(value: float, deadzone: float) -> float:
    """The raw value that ``apply_deadzone`` maps to ``value``."""
    if value == 0.0:
        return 0.0
    return (abs(value) * (1.0 - deadzone) + deadzone) * (1.0 if value > 0 else -1.0)


# Left stick drives (forward = linear, left/right = angular); blue is X and green is A by label.
PROFILES: dict[str, GamepadProfile] = {
    "f710-d": GamepadProfile(
        "f710-d", 6, 12, axis_linear=1, axis_angular=0, button_deadman=0, button_long_term=1
    ),
    "f710-x": GamepadProfile(
        "f710-x", 8, 11, axis_linear=1, axis_angular=0, button_deadman=2, button_long_term=0
    ),
    "xbox": GamepadProfile(
        "xbox", 8, 11, axis_linear=1, axis_angular=0, button_deadman=2, button_long_term=0
    ),
}


def get_profile(name: str) -> GamepadProfile:
    """The profile called ``name``; a ``ConfigError`` that lists the known ones otherwise."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ConfigError(
            "gamepad.profile", f"unknown profile {name!r}; known: {', '.join(PROFILES)}"
        ) from None
