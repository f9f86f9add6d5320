"""``python -m piezoctl.analysis.casestudies fit-lqr-fig8``: see
:mod:`piezoctl.analysis.casestudies.lqr_fit`."""

from piezoctl.analysis.casestudies.lqr_fit import _main

raise SystemExit(_main())
