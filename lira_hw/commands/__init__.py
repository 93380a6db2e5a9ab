"""The core's one-shot commands and command lines: each module offers ``add_arguments`` and ``run``.

Long-running nodes live in ``lira_hw.nodes``; a command here opens one for ``lira-hw up`` or looks at
the bus (``echo``, ``pub``, ``topics``) and ends.
"""
