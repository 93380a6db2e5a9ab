"""``lira-hw bench`` (``command``) and its benchmarks, one module each (``bus``, ``sim``, ``learn``,
``drivers``, ``record``, ``view``, ``soak`` and ``soak_hw``; ``calibration`` lives in its own room),
with what they run on: a node under its devices' load (``node_load``), the base's command latency
(``base_latency``), a Foxglove client written from the spec (``foxglove_client``), and what both soaks
watch (``soak_watch``).

May import: lira_hw, sim, drivers, tools.teaching, tools.calibration.
"""
