"""lira-hw: teach a small mobile robot to drive from its sensors with LIRA, on hardware or in PyBullet."""

__version__ = "0.1.0"
