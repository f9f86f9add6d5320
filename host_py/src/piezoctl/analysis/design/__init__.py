"""Controller design: sliding manifolds by pole placement and the robustness bounds.

This package turns a plant preset (``config/plants/*.toml``) and a set of desired
sliding-mode poles into the numbers of the paper's Table 5 (ICSMC, Section 3) and
Table 3 (CSMC, Appendix B), and writes an ICSMC controller preset in the schema of
``config/controllers/icsmc_paper.toml``.

Functions
---------
manifold_coefficients
    c1..c5 of eq. (12) from four poles of the ICSMC/IVSC sliding dynamics.
csmc_manifold_coefficients
    c1..c4 of eq. (B.4) from three poles of the CSMC sliding dynamics.
sliding_matrix, csmc_sliding_matrix
    The sliding-mode dynamics matrices (for checking the placed poles).
icsmc_bounds, csmc_bounds
    alpha, beta, gamma (and tau for CSMC): nominal, sup, inf, and the "bar" values
    with the conventions that reproduce the printed tables.
design_icsmc, write_controller_toml
    A whole ICSMC design as the tables of a controller TOML, and the file itself.
lqr_design, augmented_plant
    LQR gains with integral action for the augmented nominal plant.

Modules: :mod:`.uncertainty` (box, intervals), :mod:`.manifold`, :mod:`.bounds`,
:mod:`.icsmc` (whole design, TOML), :mod:`.lqr`.

Conventions (see ``docs/decisions/004-design-bounds.md``)
---------------------------------------------------------
* sup/inf are computed *term by term*: each of alpha_i, beta, gamma, tau is expanded
  into a sum of monomials in the uncertain parameters (m, g, k, k1, k2, k3, L, R); each
  monomial gets its exact range over the box (every parameter appears once in it) and
  the ranges are added. Parameters shared by two monomials are *not* tracked, so the
  result is wider than the true range over the box -- that is what the tables did.
* ``alpha_bar`` is the nominal alpha (not the midpoint of eq. 17).
* ``beta_bar`` is the midpoint of eq. (18) with the disturbance one-sided,
  ``F_m in [0, F_m_max]``, so ``inf beta = 0`` and ``beta_bar = sup beta / 2``.
* ICSMC ``gamma_bar = L/c4`` (nominal, equal to the midpoint since gamma is linear in L).
  CSMC ``gamma_bar`` and ``tau_bar`` are midpoints (eq. B.15; for tau also nominal).
"""

from .bounds import CsmcBounds, IcsmcBounds, csmc_bounds, icsmc_bounds
from .icsmc import design_icsmc, fmt_pole, write_controller_toml
from .lqr import augmented_plant, lqr_design
from .manifold import (
    PAPER_CSMC_POLES,
    PAPER_ICSMC_POLES,
    csmc_manifold_coefficients,
    csmc_sliding_matrix,
    manifold_coefficients,
    sliding_matrix,
)
from .uncertainty import Interval, Uncertainty

__all__ = [
    "PAPER_CSMC_POLES",
    "PAPER_ICSMC_POLES",
    "CsmcBounds",
    "IcsmcBounds",
    "Interval",
    "Uncertainty",
    "augmented_plant",
    "csmc_bounds",
    "csmc_manifold_coefficients",
    "csmc_sliding_matrix",
    "design_icsmc",
    "fmt_pole",
    "icsmc_bounds",
    "lqr_design",
    "manifold_coefficients",
    "sliding_matrix",
    "write_controller_toml",
]
