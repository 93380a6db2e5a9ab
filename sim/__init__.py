"""The PyBullet simulation behind the same device interfaces as the robot.

``world`` (seeded worlds as data) and ``polyline`` (centre-line geometry) need only numpy;
``physics`` is the PyBullet world, ``devices`` the ``sim`` backend's base, LiDAR and camera,
``planner`` the path a careful driver takes, ``foresight`` where a command leads, ``gamepad`` the
scripted user (a ``Gamepad`` that knows the ground truth), ``drive`` that user alone at the wheel,
``course`` the course as markers for a viewer, ``node`` the sim on the bus, ``flags`` and
``settings`` its options and config sections. ``world_source`` feeds the wire-level emulators
(``drivers.emulators``) from the PyBullet world, so the real drivers can run against the simulated
robot.
"""
