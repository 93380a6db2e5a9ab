"""The offline work around the robot, one room (subpackage) per job; each room's docstring says what it
holds and what it may import.

- ``teaching``: the simulated teaching session (``lira-hw sim``), one lap over the bus, the experts'
  training by demonstration (``lira-hw expert``);
- ``experiment``: the paper's experiments (``lira-hw experiment``), their runs, reports and effort;
- ``calibration``: whether a policy's confidence predicts its mistakes (``lira-hw bench calibration``);
- ``logs``: what is done with MCAP logs afterwards (``lira-hw log``, ``lira-hw relearn``);
- ``bench``: ``lira-hw bench`` and its benchmarks.

``plots`` (matplotlib helpers) is shared by all of them and imports no room. Every room may import
``lira_hw`` and ``sim``; imports between rooms point one way, teaching first, so none points back.
"""
