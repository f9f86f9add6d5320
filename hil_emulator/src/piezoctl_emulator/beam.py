"""Single-mode plant coefficients of the Table 2 beam (Appendix A of the paper).

Computes m, g, k, k1, k2, k3 of eq. (8) for the cantilever of Table 2 with one
assumed mode, by Gauss-Legendre quadrature of the Appendix A integrals:

- ``m = m_b + m_p``: ``rho_b*A_b*int_0^lb phi^2`` + ``rho_p*w_p*h_p*int_patch phi^2``
- ``k = k_b + k_p``: ``E_b*I_b*int_0^lb phi''^2`` + ``E*I_pz*int_patch phi''^2`` where
  ``I_pz = w_p*((h_b/2+h_p)^3 - (h_b/2)^3)/3`` (patch about the beam mid-plane) and
  E is ``E_p`` (what the paper's tables used, docs/paper-notes.md section 1) or ``c11D``
  (what eq. A.7 writes)
- ``k1 = F_p*h31*int_patch phi'' / A_e``, ``k3 = F_p*g31*(c11D+c12D)*int_patch phi'' / A_e``
  with ``F_p = w_p*((h_b/2+h_p)^2 - (h_b/2)^2)/2`` and electrode area ``A_e = w_p*l_p``
- ``k2 = (w_p*h_p*l_p)*2*h31*g31 / A_e^2`` (+ ``h_p*beta_5/A_e`` for the linear MRC
  element, folded in like the ``paper`` preset)
- ``g = C_b*int_0^lb phi^2``

Two mode shapes are available: ``"euler_bernoulli"``, the first clamped-free mode
normalized to ``phi(l_b) = 1`` (what the text states), and ``"x2"``, ``phi = x^2``
(what the paper's tables were really computed with; reproduces ``paper.toml``).

Higher modes (:func:`beam_modes`): mode n uses the n-th clamped-free Euler-Bernoulli
shape (``beta_n l`` the n-th root of ``1 + cos cosh = 0``: 1.8751, 4.6941, 7.8548),
normalized to ``phi_n(l_b) = 1``, with the same integrals per mode: ``m_n``, ``k_n``,
``k1_n``, ``k3_n`` (the patch's curvature integral ``int_patch phi_n''``) and
``g_n = C_b*int phi_n^2``, i.e. the paper's uniform (mass-proportional) damping: every mode
decays at ``g_n/(2 m_n) ~ C_b/(2 rho_b A_b) = 1.09 1/s``, so ``zeta_n ~ 1/omega_n``
(0.59 %, 0.096 %, 0.034 %). Each mode keeps only its own diagonal terms: the patch's
cross terms ``int_patch phi_i phi_j`` and ``int_patch phi_i'' phi_j''`` that couple the
shapes are left out: normalized, ``k_ij/sqrt(k_ii k_jj)`` is at most 1.35 % (k_12) and
``m_ij/sqrt(m_ii m_jj)`` 0.56 % (m_23); the full 3x3 eigenproblem moves the frequencies by
less than 0.01 %.

Run ``python -m piezoctl_emulator.beam --write`` to regenerate
``config/plants/euler_bernoulli.toml``, ``euler_bernoulli_3modes.toml`` and
``paper_strong_3modes.toml``.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

__all__ = [
    "BETA_LINEAR",
    "TABLE2",
    "beam_coefficients",
    "beam_modes",
    "cantilever_beta_l",
    "main",
    "mode_shape",
    "placed_modes",
    "render_modes_toml",
    "render_toml",
]

#: Table 2 of the paper (SI units).
TABLE2: dict[str, float] = {
    "l_b": 0.3, "w_b": 0.0381, "h_b": 0.003175,
    "rho_b": 7.8335e3, "E_b": 1.9818e11, "C_b": 2.0576,
    "w_p": 0.0343, "h_p": 0.000267, "x_l": 0.02, "x_r": 0.0724,
    "rho_p": 7.8e3, "E_p": 6.2e10,
    "h31": -1.35e9, "g31": -9.5e-3, "c11D": 10.64e10, "c12D": -5.68e10,
    "L": 76.0, "R": 3090.0,
}

#: Table 1 element 5 (e_rc = inf), V*m/C: the linear MRC element.
BETA_LINEAR = 1.67796e6

_GL_X, _GL_W = np.polynomial.legendre.leggauss(96)


def _integrate(f: Callable[[np.ndarray], np.ndarray], a: float, b: float) -> float:
    """Gauss-Legendre quadrature; the integrands are entire functions, so 96 nodes
    are exact to rounding."""
    x = 0.5 * (b - a) * _GL_X + 0.5 * (b + a)
    return float(0.5 * (b - a) * np.sum(_GL_W * f(x)))


#: Starting points of the Newton iteration for the first roots of 1 + cos cosh = 0.
_ROOT_GUESS = (1.875, 4.694, 7.855, 10.996, 14.137, 17.279, 20.420, 23.562)


def cantilever_beta_l(n: int = 1) -> float:
    """n-th root of ``1 + cos(x)*cosh(x) = 0`` (1.8751, 4.6941, 7.8548, ...), by Newton
    iteration.

    Parameters
    ----------
    n : int, optional
        Mode number, 1..8 (default 1).
    """
    if not 1 <= n <= len(_ROOT_GUESS):
        raise ValueError(f"n: must be 1..{len(_ROOT_GUESS)}, got {n!r}")
    x = _ROOT_GUESS[n - 1]
    for _ in range(50):
        f = 1.0 + math.cos(x) * math.cosh(x)
        df = -math.sin(x) * math.cosh(x) + math.cos(x) * math.sinh(x)
        dx = f / df
        x -= dx
        if abs(dx) < 1e-15:
            break
    return x


def mode_shape(kind: str, l_b: float, n: int = 1
               ) -> tuple[Callable[[np.ndarray], np.ndarray], Callable[[np.ndarray], np.ndarray]]:
    """Return ``(phi, phi'')`` for ``kind`` in {"euler_bernoulli", "x2"}.

    Parameters
    ----------
    kind : {"euler_bernoulli", "x2"}
        Mode shape of the cantilever.
    l_b : float
        Beam length [m].
    n : int, optional
        Mode number of the Euler-Bernoulli shape (default 1; ``"x2"`` has only 1).
    """
    if kind == "x2":
        if n != 1:
            raise ValueError(f"n: the x2 shape has one mode, got {n!r}")
        return (lambda x: x * x), (lambda x: 2.0 + 0.0 * x)
    if kind != "euler_bernoulli":
        raise ValueError(f"mode: must be 'euler_bernoulli' or 'x2', got {kind!r}")
    bl = cantilever_beta_l(n)
    b = bl / l_b
    sig = (math.cosh(bl) + math.cos(bl)) / (math.sinh(bl) + math.sin(bl))
    norm = (math.cosh(bl) - math.cos(bl)) - sig * (math.sinh(bl) - math.sin(bl))  # phi_raw(l_b)

    def phi(x: np.ndarray) -> np.ndarray:
        bx = b * x
        return (np.cosh(bx) - np.cos(bx) - sig * (np.sinh(bx) - np.sin(bx))) / norm

    def phi2(x: np.ndarray) -> np.ndarray:
        bx = b * x
        return b * b * (np.cosh(bx) + np.cos(bx) - sig * (np.sinh(bx) + np.sin(bx))) / norm

    return phi, phi2


def beam_coefficients(table: dict[str, float] | None = None, *, mode: str = "euler_bernoulli",
                      patch_modulus: str = "E_p", fold_linear_mrc: bool = True,
                      n: int = 1) -> dict[str, float]:
    """Compute the eq. (8) coefficients from Table 2.

    Parameters
    ----------
    table : dict, optional
        Table 2 values (defaults to :data:`TABLE2`).
    mode : {"euler_bernoulli", "x2"}
        Assumed mode shape.
    patch_modulus : {"E_p", "c11D"}
        Patch modulus used in k_p.
    fold_linear_mrc : bool
        Add the linear MRC element (Table 1, beta_5) to k2.
    n : int, optional
        Mode number (default 1): the coefficients of mode n's own equation (8a) and its
        couplings; k2, L, R are the patch's and the shunt's (the same for every mode).

    Returns
    -------
    dict
        m, g, k, k1, k2, k3, L, R, phi_l, h_p, w_p, l_p plus intermediate values
        (m_b, m_p, k_b, k_p, k2_patch, k2_mrc_linear, f_mech_hz, f_shunt_hz).
    """
    t = dict(TABLE2 if table is None else table)
    if patch_modulus not in ("E_p", "c11D"):
        raise ValueError(f"patch_modulus: must be 'E_p' or 'c11D', got {patch_modulus!r}")
    phi, phi2 = mode_shape(mode, t["l_b"], n)
    lb, wb, hb = t["l_b"], t["w_b"], t["h_b"]
    wp, hp, xl, xr = t["w_p"], t["h_p"], t["x_l"], t["x_r"]
    lp = xr - xl
    area_e = wp * lp  # electrode area: D = Q / (w_p l_p), not eq. A.11's h_p l_p
    sq = lambda f: (lambda x: f(x) ** 2)
    m_b = t["rho_b"] * wb * hb * _integrate(sq(phi), 0.0, lb)
    m_p = t["rho_p"] * wp * hp * _integrate(sq(phi), xl, xr)
    k_b = t["E_b"] * wb * hb ** 3 / 12.0 * _integrate(sq(phi2), 0.0, lb)
    z0, z1 = hb / 2.0, hb / 2.0 + hp  # patch faces measured from the beam mid-plane
    i_pz = wp * (z1 ** 3 - z0 ** 3) / 3.0
    f_p = wp * (z1 ** 2 - z0 ** 2) / 2.0
    k_p = t[patch_modulus] * i_pz * _integrate(sq(phi2), xl, xr)
    j1 = _integrate(phi2, xl, xr)
    k1 = f_p * t["h31"] * j1 / area_e
    k3 = f_p * t["g31"] * (t["c11D"] + t["c12D"]) * j1 / area_e
    k2_patch = (wp * hp * lp) * 2.0 * t["h31"] * t["g31"] / area_e ** 2
    k2_lin = hp * BETA_LINEAR / area_e
    k2 = k2_patch + (k2_lin if fold_linear_mrc else 0.0)
    g = t["C_b"] * _integrate(sq(phi), 0.0, lb)
    m = m_b + m_p
    k = k_b + k_p
    return {
        "m": m, "g": g, "k": k, "k1": k1, "k2": k2, "k3": k3,
        "L": t["L"], "R": t["R"], "phi_l": float(phi(np.array(lb))),
        "h_p": hp, "w_p": wp, "l_p": lp,
        "m_b": m_b, "m_p": m_p, "k_b": k_b, "k_p": k_p,
        "k2_patch": k2_patch, "k2_mrc_linear": k2_lin,
        "f_mech_hz": math.sqrt(k / m) / (2.0 * math.pi),
        "f_shunt_hz": math.sqrt(k2 / t["L"]) / (2.0 * math.pi),
    }


def render_toml(c: dict[str, float], alt_k: float | None = None) -> str:
    """Render coefficients from :func:`beam_coefficients` in the ``paper.toml`` schema.

    Parameters
    ----------
    c : dict of str to float
        Coefficients from :func:`beam_coefficients`.
    alt_k : float, optional
        The stiffness k [N/m] with c11D instead of E_p (eq. A.7), named in a comment.
    """
    def num(v: float) -> str:
        # 8 significant digits, always a TOML float literal, padded so comments align
        s = f"{v:.8g}"
        if not any(ch in s for ch in ".en"):
            s += ".0"
        return s.ljust(12)

    alt = (f"#    (c11D instead of E_p, as eq. A.7 writes, would give k = {alt_k:.6g} N/m,\n"
           f"#    sqrt(k/m)/2pi = {math.sqrt(alt_k / c['m']) / (2 * math.pi):.4g} Hz);\n") if alt_k else ""
    return f"""\
# GENERATED FILE - do not edit by hand.  Regenerate with
#     python -m piezoctl_emulator.beam --write
# (hil_emulator/src/piezoctl_emulator/beam.py), which integrates the Appendix A
# expressions numerically for the Table 2 beam.  SI units throughout.
#
# The physical single-mode plant the paper's text describes: first clamped-free
# Euler-Bernoulli mode normalised to phi(l_b) = 1, so y = q.  This is NOT the plant
# the paper's Tables 3-5 were computed with (that is config/plants/paper.toml,
# phi(x) = x^2); a controller must be designed anew for it (docs/paper-notes.md section 1).
# Conventions, the same as paper.toml except the mode shape and L:
#  - D = Q / (w_p l_p) (electrode area; eq. A.11's h_p l_p is an erratum);
#  - k_p uses the patch Young's modulus E_p (as the paper's tables did)
{alt}#  - patch bending about the beam mid-plane (no neutral-axis shift), F_p and I_pz
#    are the first and second moments of the patch cross-section about it;
#  - k2 INCLUDES the linear MRC element of Table 1 (beta_5 = 1.67796e6, e_rc = inf):
#    k2 = {c['k2_patch']:.6g} (patch, 2 h31 g31 h_p / (w_p l_p)) + {c['k2_mrc_linear']:.6g}
#    (h_p beta_5 / (w_p l_p)), because the table1 hysteresis preset lists only
#    elements 1-4 - exactly as in paper.toml, so the two presets are consistent;
#  - L = 76 H and R = 3090 ohm as printed in Table 2.  Note the shunt is tuned to
#    the paper plant, not to this beam: sqrt(k2/L)/2pi = {c['f_shunt_hz']:.4g} Hz versus
#    sqrt(k/m)/2pi = {c['f_mech_hz']:.4g} Hz here.
# Intermediate values: m_b = {c['m_b']:.6g}, m_p = {c['m_p']:.6g} kg; k_b = {c['k_b']:.6g},
# k_p = {c['k_p']:.6g} N/m.  They reproduce docs/paper-notes.md section 1 (m = 0.07108,
# g = 0.15432, k = 2389.6 (E_p), k1 = -19108, k2 = 3.8104e6 + linear element,
# k3 = -6669.5).
[plant]
name = "euler_bernoulli"
description = "Table 2 beam, first Euler-Bernoulli cantilever mode (phi(l)=1), {c['f_mech_hz']:.4g} Hz"
m = {num(c['m'])} # kg, equivalent mass
g = {num(c['g'])} # N s/m, equivalent damping (C_b * int phi^2)
k = {num(c['k'])} # N/m, equivalent stiffness (E_p in k_p)
k1 = {num(c['k1'])} # N/C, electromechanical coupling (mechanical eq.)
k2 = {num(c['k2'])} # V/C, inverse patch capacitance incl. the linear MRC element
k3 = {num(c['k3'])} # V/m, electromechanical coupling (electrical eq.)
L = {num(c['L'])} # H, shunt inductance (Table 2)
R = {num(c['R'])} # ohm, shunt resistance (Table 2)
phi_l = {num(c['phi_l'])} # tip mode-shape value: y = phi_l * q

[patch]
h_p = {num(c['h_p'])} # m, patch thickness (f(Q) = h_p * sum E_rc)
w_p = {num(c['w_p'])} # m, patch width
l_p = {num(c['l_p'])} # m, patch length x_r - x_l (electrode area w_p * l_p)

[hysteresis]
preset = "table1"  # config/hysteresis/table1.toml (finite elements 1-4 only)
"""


def beam_modes(n_modes: int = 3, table: dict[str, float] | None = None, *,
               patch_modulus: str = "E_p") -> list[dict[str, float]]:
    """The first ``n_modes`` Euler-Bernoulli modes of the Table 2 beam with the patch,
    each from :func:`beam_coefficients` (its own Appendix A integrals, phi_n(l_b) = 1).

    Parameters
    ----------
    n_modes : int, optional
        How many modes (default 3).
    table : dict, optional
        Table 2 values (defaults to :data:`TABLE2`).
    patch_modulus : {"E_p", "c11D"}
        Patch modulus used in k_p.

    Returns
    -------
    list of dict
        One :func:`beam_coefficients` dict per mode, plus ``zeta`` (``g/(2 sqrt(k m))``).
    """
    out = []
    for n in range(1, n_modes + 1):
        c = beam_coefficients(table, patch_modulus=patch_modulus, n=n)
        c["zeta"] = c["g"] / (2.0 * math.sqrt(c["k"] * c["m"]))
        out.append(c)
    return out


def placed_modes(first: dict[str, float], physical: list[dict[str, float]]
                 ) -> list[dict[str, float]]:
    """Higher modes for a plant whose mode 1 is ``first`` (e.g. the ``paper`` coefficients,
    which are not those of a physical beam): mode n's m, g, k, k1, k3, phi_l are mode 1's
    times the ratio mode n / mode 1 of the ``physical`` beam. So the frequency ratios
    (6.17, 17.19 for Table 2), the damping (same decay rate), and each mode's share of the
    tip and charge responses are the physical beam's.

    Parameters
    ----------
    first : dict
        Mode 1: m, g, k, k1, k3, phi_l.
    physical : list of dict
        :func:`beam_modes` of the physical beam (mode 1 first).

    Returns
    -------
    list of dict
        Modes 2.. with m, g, k, k1, k3, phi_l.
    """
    p1 = physical[0]
    keys = ("m", "g", "k", "k1", "k3", "phi_l")
    return [{key: first[key] * (pn[key] / p1[key]) for key in keys} for pn in physical[1:]]


def _num(v: float) -> str:
    s = f"{v:.8g}"
    if not any(ch in s for ch in ".en"):
        s += ".0"
    return s


def render_modes_toml(name: str, description: str, header: str, plant: dict[str, float],
                      patch: dict[str, float], modes: list[dict[str, float]],
                      hysteresis: str) -> str:
    """A multi-mode plant file: ``[plant]`` (mode 1 and the shunt), ``[patch]``, ``[modes]``
    (lists, one entry per higher mode) and ``[hysteresis]``.

    Parameters
    ----------
    name, description : str
        ``[plant] name`` and ``description``.
    header : str
        Comment lines (with their ``#``) on top of the file.
    plant : dict
        m, g, k, k1, k2, k3, L, R, phi_l.
    patch : dict
        h_p, w_p, l_p.
    modes : list of dict
        The higher modes: m, g, k, k1, k3, phi_l each.
    hysteresis : str
        ``[hysteresis] preset``.
    """
    units = {"m": "kg", "g": "N s/m", "k": "N/m", "k1": "N/C", "k2": "V/C", "k3": "V/m",
             "L": "H", "R": "ohm", "phi_l": "1", "h_p": "m", "w_p": "m", "l_p": "m"}
    lines = ["# GENERATED FILE - do not edit by hand.  Regenerate with",
             "#     python -m piezoctl_emulator.beam --write", header.rstrip("\n"),
             "[plant]", f'name = "{name}"', f'description = "{description}"']
    lines += [f"{key} = {_num(plant[key]).ljust(14)} # {units[key]}"
              for key in ("m", "g", "k", "k1", "k2", "k3", "L", "R", "phi_l")]
    lines += ["", "[patch]"]
    lines += [f"{key} = {_num(patch[key]).ljust(14)} # {units[key]}" for key in ("h_p", "w_p", "l_p")]
    lines += ["", "[modes]",
              f'description = "bending modes 2..{len(modes) + 1}: '
              + ", ".join(f"{math.sqrt(md['k'] / md['m']) / (2 * math.pi):.2f} Hz" for md in modes)
              + '"']
    for key in ("m", "g", "k", "k1", "k3", "phi_l"):
        lines.append(f"{key} = [{', '.join(_num(md[key]) for md in modes)}]  # {units[key]}")
    lines += ["", "[hysteresis]", f'preset = "{hysteresis}"', ""]
    return "\n".join(lines)


def _modes_header(modes: list[dict[str, float]], what: str) -> str:
    f1 = math.sqrt(modes[0]["k"] / modes[0]["m"]) / (2.0 * math.pi)
    rows = []
    for i, md in enumerate(modes, start=1):
        f = math.sqrt(md["k"] / md["m"]) / (2.0 * math.pi)
        z = md["g"] / (2.0 * math.sqrt(md["k"] * md["m"]))
        rows.append(f"#   mode {i}: {f:8.3f} Hz ({f / f1:.4g} x mode 1), zeta {z * 100:.3f} %, "
                    f"static tip per coupling phi_l*k1/k = {md['phi_l'] * md['k1'] / md['k']:.4g} m/C")
    return what + "\n".join(rows) + "\n"


def modes_presets() -> dict[str, str]:
    """The generated multi-mode presets: file name -> text (``euler_bernoulli_3modes.toml``,
    ``paper_strong_3modes.toml``)."""
    phys = beam_modes(3)
    c1 = phys[0]
    patch = {"h_p": c1["h_p"], "w_p": c1["w_p"], "l_p": c1["l_p"]}
    eb_header = (
        "# The Table 2 beam with its first three Euler-Bernoulli cantilever modes (each\n"
        "# phi_n(l_b) = 1, so the tip is q_1 + q_2 + q_3), per mode from the Appendix A\n"
        "# integrals with the patch (beam.py: beam_modes); [plant] is mode 1 and the shunt,\n"
        "# exactly as config/plants/euler_bernoulli.toml, [modes] holds modes 2 and 3.\n"
        "# Modal damping: the paper's uniform C_b, g_n = C_b int phi_n^2 (every mode decays at\n"
        "# g/(2m) = 1.09 1/s). The patch's cross terms between the modes are left out (at\n"
        "# most 1.35 % of the diagonal; they would move the frequencies by < 0.01 %).\n"
        "# The design model (linear_model) stays mode 1: modes 2, 3 are unmodelled dynamics.\n")
    eb = render_modes_toml(
        "euler_bernoulli_3modes",
        "Table 2 beam, three Euler-Bernoulli cantilever modes (phi_n(l)=1)",
        _modes_header(phys, eb_header), c1, patch, phys[1:], "table1")
    from piezoctl_core.plant import load_plant_params

    paper = load_plant_params("paper_strong")
    first = {key: getattr(paper, key) for key in ("m", "g", "k", "k1", "k2", "k3", "L", "R",
                                                    "phi_l")}
    higher = placed_modes(first, phys)
    ps_header = (
        "# paper_strong (config/plants/paper_strong.toml: the paper's Tables 3-5 mode and the\n"
        "# strong_pzt actuator) with two physically placed higher modes: mode n's m, g, k, k1,\n"
        "# k3, phi_l are paper_strong's times the ratio mode n / mode 1 of the physical Table 2\n"
        "# beam (euler_bernoulli_3modes; beam.py: placed_modes). So the frequency ratios are\n"
        "# that beam's (6.17 and 17.19 with the patch; 6.267 and 17.547 for the bare beam),\n"
        "# the damping decays at the same rate, and each mode's share of the tip and charge\n"
        "# responses is the physical one. [plant] is paper_strong's, unchanged.\n")
    ps = render_modes_toml(
        "paper_strong_3modes",
        "paper_strong with physically placed modes 2 and 3 (x6.17, x17.19)",
        _modes_header([first, *higher], ps_header), first,
        {"h_p": paper.h_p, "w_p": paper.w_p, "l_p": paper.l_p}, higher, "strong_pzt")
    return {"euler_bernoulli_3modes.toml": eb, "paper_strong_3modes.toml": ps}


def main(argv: list[str] | None = None) -> int:
    """Command line: print (default) or ``--write`` the euler_bernoulli preset."""
    ap = argparse.ArgumentParser(prog="python -m piezoctl_emulator.beam",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true",
                    help="write config/plants/euler_bernoulli.toml and the multi-mode "
                    "presets euler_bernoulli_3modes.toml, paper_strong_3modes.toml (else "
                    "print euler_bernoulli.toml)")
    ap.add_argument("--output", type=Path, default=None,
                    help="write to this path instead (implies --write)")
    args = ap.parse_args(argv)
    c = beam_coefficients()
    alt = beam_coefficients(patch_modulus="c11D")["k"]
    text = render_toml(c, alt_k=alt)
    if args.write or args.output is not None:
        if args.output is not None:
            out = args.output
        else:
            from piezoctl_core.preset_paths import config_dir
            out = config_dir() / "plants" / "euler_bernoulli.toml"
        out.write_text(text, encoding="utf-8")
        print(f"wrote {out}", file=sys.stderr)
        if args.output is None:
            for fname, body in modes_presets().items():
                path = out.parent / fname
                path.write_text(body, encoding="utf-8")
                print(f"wrote {path}", file=sys.stderr)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
