"""Slamtec RPLiDAR A1/A2/A3: protocol decoders (``protocol``), revolutions (``scan``), the driver."""

from drivers.rplidar.lidar import RPLidar

__all__ = ["RPLidar"]
