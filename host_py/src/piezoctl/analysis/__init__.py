"""The analyses built on the engines (the ``analysis/`` room of the architecture).

Identification (:mod:`~piezoctl.analysis.identify`, ``identify_checks``,
``identify_hysteresis``, ``identify_report``), robustness (:mod:`~piezoctl.analysis.robust`,
``robust_chain`` the check through the chain with ``chain_linear`` its linearized loop),
reports (:mod:`~piezoctl.analysis.report`, ``report_chain``, ``report_progress``),
``tracking`` (the tracking figures of a design) and ``frf`` (the frequency response
measured from an excitation run). See docs/architecture.md.
"""
