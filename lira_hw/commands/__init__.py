"""The core's command lines and one-shot commands: each module offers ``add_arguments`` and ``run``.

``up`` opens the driver node (``lira_hw.nodes``); ``echo``, ``pub``, ``topics`` and ``status`` look
at the bus or drive it from a terminal and end; ``show_config`` prints the effective config.
"""
