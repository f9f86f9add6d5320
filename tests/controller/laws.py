"""Test helpers shared by the comparisons of the C laws with their Python references."""

from __future__ import annotations

import pytest
from piezoctl_emulator.hysteresis import MRCModel

#: The variants a reference comparison runs over: anti-windup on/off, fhat on/off.
EVERY_VARIANT = pytest.mark.parametrize(
    ("antiwindup", "use_fhat"), [(a, f) for f in (True, False) for a in (True, False)])


def variant(params, antiwindup: bool, use_fhat: bool):
    """``params`` with the anti-windup switch set and, unless ``use_fhat``, no estimator."""
    params = params.with_(antiwindup=antiwindup)
    return params if use_fhat else params.with_(mrc=None)


def python_mrc(params) -> MRCModel | None:
    """The emulator's (independent) MRC model of ``params.mrc`` (None without one)."""
    m = params.mrc
    return None if m is None else MRCModel(m.beta, m.e_rc, m.gamma, m.h_p, m.area)
