"""The firmware's default parameters as the host computes them, for the firmware's
generator: ``python -m piezoctl.firmware_defaults ... -o params.json``, then
``controller_c/firmware/tools/gen_params.py --params params.json`` renders ``params_gen.h``.

The host calls into the firmware's build this way round (the firmware's tools import
``piezoctl_core`` only): the controller through the one loader,
:meth:`piezoctl.laws.controller.IcsmcParams.from_toml`, and the observer designed for
Ts = 1 / rate by :func:`piezoctl.observer.load_observer_design` (numpy + scipy) -- the same
scaled matrices (``ObserverDesign.scaled()``) and MRC parameters the host's ``Observer``
passes to cffi. Every number is the exact double the host uses (JSON keeps a float's
``repr``); the generator casts it to ``pz_real``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

#: What the generator's header names as the controller's source.
CONTROLLER_SOURCE = "piezoctl.laws.controller.IcsmcParams"


def controller_params(controller: str, Ts: float) -> dict[str, Any]:
    """An ICSMC preset's parameters as ``pz_icsmc_params_t`` takes them.

    Parameters
    ----------
    controller : str
        Controller preset name (``config/controllers/``) or TOML file; kind ``icsmc``.
    Ts : float
        Sample time [s].
    """
    from piezoctl.laws.controller import IcsmcParams

    p = IcsmcParams.from_toml(controller, Ts=Ts)
    mrc = None
    if p.mrc is not None:
        mrc = dict(beta=list(p.mrc.beta), e_rc=list(p.mrc.e_rc), gamma=p.mrc.gamma,
                   h_p=p.mrc.h_p, area=p.mrc.area)
    return dict(Ts=p.Ts, phi_l=p.phi_l, c=list(p.c), cb_bar=p.cb_bar,
                alpha_bar=list(p.alpha_bar), alpha_sup=list(p.alpha_sup),
                delta=list(p.delta), beta_bar=p.beta_bar, beta_sup=p.beta_sup,
                gamma_bar=p.gamma_bar, gamma_sup=p.gamma_sup, gamma_inf=p.gamma_inf,
                delta_d=p.delta_d, lam=p.lam, u_limit=p.u_limit,
                antiwindup=p.antiwindup, mrc=mrc, name=p.name)


def observer_params(observer: str, Ts: float) -> dict[str, Any]:
    """An observer preset designed for ``Ts``, as ``pz_observer_params_t`` takes it.

    Parameters
    ----------
    observer : str
        Observer preset name (``config/observers/``) or TOML file.
    Ts : float
        Sample time [s] the observer is designed for.
    """
    from piezoctl.observer import load_observer_design

    d = load_observer_design(observer, Ts)
    m = d.scaled()
    mrc = None
    if d.mrc is not None:
        mrc = dict(beta=list(d.mrc.beta), e_rc=list(d.mrc.e_rc), gamma=d.mrc.gamma,
                   h_p=d.mrc.h_p, area=d.mrc.area)
    return dict(
        name=d.name, kind=d.kind, x_scale=[float(v) for v in d.x_scale],
        y_scale=[float(v) for v in d.y_scale],
        ad_delta=[[float(v) for v in row] for row in m["ad_delta"]],
        bd=[float(v) for v in m["bd"]],
        c=[[float(v) for v in row] for row in m["c"]],
        l=[[float(v) for v in row] for row in m["l"]],
        channel_mask=int(d.channel_mask), mrc=mrc,
        poles=float(max(abs(complex(e)) for e in d.eigenvalues)),
    )


def main(argv: list[str] | None = None) -> int:
    """``python -m piezoctl.firmware_defaults --controller C --observer O --rate-hz R -o F``.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``).
    """
    ap = argparse.ArgumentParser(prog="python -m piezoctl.firmware_defaults",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="icsmc_paper",
                    help="preset name in config/controllers or a .toml path")
    ap.add_argument("--observer", default="paper_kalman",
                    help="preset name in config/observers or a .toml path")
    ap.add_argument("--no-observer", action="store_true", help="controller only")
    ap.add_argument("--rate-hz", type=float, default=10000.0)
    ap.add_argument("-o", "--output", required=True, help="the JSON file for gen_params.py")
    a = ap.parse_args(argv)
    if not a.rate_hz > 0:
        print(f"firmware_defaults: --rate-hz must be > 0, got {a.rate_hz!r}", file=sys.stderr)
        return 2
    Ts = 1.0 / a.rate_hz
    try:
        doc = {"rate_hz": a.rate_hz, "controller_source": CONTROLLER_SOURCE,
               "controller": controller_params(a.controller, Ts),
               "observer": None if a.no_observer else observer_params(a.observer, Ts)}
    except (OSError, ValueError) as exc:
        print(f"firmware_defaults: {exc}", file=sys.stderr)
        return 2
    text = json.dumps(doc, indent=1) + "\n"
    out = Path(a.output)
    if not out.exists() or out.read_text() != text:  # make does not rebuild needlessly
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
