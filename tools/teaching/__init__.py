"""The simulated teaching session: ``lira-hw sim`` (``session``), one lap of the course over the real
bus in lockstep (``laps``), and the experts trained by demonstration, ``lira-hw expert`` (``experts``).

May import: lira_hw, sim, tools.plots.
"""
