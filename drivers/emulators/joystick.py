"""A stand-in for ``pygame.joystick.Joystick`` where no pad is plugged in (tests, demos).

``PygameGamepad(joystick_factory=FakeJoystick)`` opens it on a posted JOYDEVICEADDED; inputs then
arrive as real pygame events (JOYAXISMOTION, JOYBUTTONDOWN ...) posted with ``instance_id``.
"""

from __future__ import annotations


class FakeJoystick:
    """What ``pygame.joystick.Joystick(i)`` returns for an F710 in D mode: 4 axes, 12 buttons, a hat."""

    instance_id = 7

    def __init__(
        self, device_index: int, axes=(0.0, 0.0, 0.0, 0.0), buttons=(), name="Logitech Gamepad F710"
    ):
        self.device_index = device_index
        self.axes, self.pressed, self.name = list(axes), set(buttons), name

    def init(self) -> None:
        """pygame 2 joysticks are initialised on creation; kept for the API."""

    def get_instance_id(self) -> int:
        """The id pygame events carry."""
        return self.instance_id

    def get_name(self) -> str:
        """The pad's name."""
        return self.name

    def get_numaxes(self) -> int:
        """Axes (sticks)."""
        return len(self.axes)

    def get_axis(self, i: int) -> float:
        """An axis at connect time (pygame sign convention)."""
        return self.axes[i]

    def get_numbuttons(self) -> int:
        """Buttons."""
        return 12

    def get_button(self, i: int) -> int:
        """A button at connect time."""
        return int(i in self.pressed)

    def get_numhats(self) -> int:
        """The D-pad."""
        return 1

    def get_hat(self, i: int) -> tuple[int, int]:
        """The D-pad at connect time."""
        return (0, 0)
