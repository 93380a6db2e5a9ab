"""Does a policy's confidence predict its mistakes: laps judged tick by tick and the figures of a set of
judged ticks (``judge``), the reliability plot (``plot``) and ``lira-hw bench calibration`` (``bench``).

May import: lira_hw, sim, tools.plots, tools.teaching.
"""
