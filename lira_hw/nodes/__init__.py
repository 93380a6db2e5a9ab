"""The long-running nodes on the bus (driver, teach, recorder, replayer, view) and their parts.

The one-shot commands that open or look at them are in ``lira_hw.commands``.
"""
