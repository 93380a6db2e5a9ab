"""Gamepads through pygame's joystick API (headless: SDL_VIDEODRIVER=dummy), named by a profile."""

from drivers.gamepad.pygame_pad import PygameGamepad

__all__ = ["PygameGamepad"]
