"""The logs: what a run leaves behind and how it is read.

:mod:`~piezoctl.logs.recorder` and :mod:`~piezoctl.logs.logfiles` (log.csv, the sidecar,
other formats), :mod:`~piezoctl.logs.metrics` (metrics.json), the verdicts
(:mod:`~piezoctl.logs.verdict`, ``verdict_kinds``, ``chain_verdict``), the figures
(:mod:`~piezoctl.logs.plots`, ``plotting``, ``robust_plot``) and the ``--live`` view
(:mod:`~piezoctl.logs.live`, ``live_view``). See docs/architecture.md.
"""
