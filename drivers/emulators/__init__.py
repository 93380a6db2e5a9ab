"""Wire-level device emulators over a pty: the ROSbot's CORE2 firmware (rosserial and micro-ROS), an
RPLiDAR, a V4L2-like MJPEG camera and a joystick.

They speak the real byte protocols so the real drivers beside them in ``drivers/`` can be run,
tested and benchmarked without hardware; their data comes from a pluggable source (``sources``), a
synthetic room by default, or the PyBullet world (``sim.world_source``).
"""
