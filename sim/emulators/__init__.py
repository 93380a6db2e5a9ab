"""Wire-level device emulators over a pty: a ROSbot rosserial firmware and an RPLiDAR.

They speak the real byte protocols so the real drivers in ``drivers/`` can be run and tested
without hardware; their data comes from a pluggable source (``sources``), a synthetic room by default.
"""
