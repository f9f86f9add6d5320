"""``python -m piezoctl.casestudies fit-lqr-fig8``: see :mod:`piezoctl.casestudies.lqr_fit`."""

from piezoctl.casestudies.lqr_fit import _main

raise SystemExit(_main())
