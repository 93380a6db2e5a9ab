"""The paper's experiments in simulation: ``lira-hw experiment`` (``command``), its (strategy, seed)
runs in worker processes or on Dask (``runs``), the report's tables and plots (``reports``), the
person's effort (``effort``) and how the findings depend on the scripted user (``sensitivity``).

May import: lira_hw, sim, tools.plots, tools.teaching.
"""
