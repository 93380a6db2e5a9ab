"""What is done with MCAP logs after a session: ``lira-hw log`` (``info``: inspect, recover),
``lira-hw relearn`` (``relearn``: the experts and the novice rebuilt from teaching and demonstration
logs) and ``lira-hw export`` (``export``: laps as ``episodes``, written as a LeRobot dataset by
``lerobot``).

May import: lira_hw, tools.plots.
"""
