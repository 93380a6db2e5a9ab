"""What is done with MCAP logs after a session: ``lira-hw log`` (``info``: inspect, recover) and
``lira-hw relearn`` (``relearn``: the experts and the novice rebuilt from teaching and demonstration
logs).

May import: lira_hw, tools.plots.
"""
