"""Real hardware behind the ``hw`` backend: ``rosbot`` (the base, either firmware), ``rplidar``, ``camera``,
``gamepad``.

``serial_link`` is the shared self-reopening serial port; ``probe`` is ``lira-hw probe``; ``emulators``
are the devices' wire-level emulators the drivers are tested and benchmarked against; ``deploy/``
holds the systemd unit and udev rules (see docs/robot-install.md).
"""
