#!/usr/bin/env python3
"""Generate ``params_gen.h``: the firmware's default controller and observer parameters.

``pz_default_params`` (``pz_icsmc_params_t``) comes from a controller preset;
``pz_default_observer_params`` (``pz_observer_params_t``) from an observer preset
(default ``config/observers/paper_kalman.toml``) designed for Ts = 1 / rate.

This tool imports ``piezoctl_core`` only. The host computes what needs its code and hands
it over as data: ``python -m piezoctl.firmware_defaults --controller C --observer O
--rate-hz R -o params.json`` (the one controller loader, ``IcsmcParams.from_toml``, and the
observer design, numpy + scipy: the same scaled matrices and MRC parameters the host's
``Observer`` passes to cffi), then ``gen_params.py --params params.json`` renders it; the
firmware Makefile runs both. Without ``--params`` (a firmware-only checkout, or
``--standalone``) a small tomllib reader below reads the controller preset, the nominal plant
it names (``config/plants/<nominal_plant>.toml``, through ``piezoctl_core.plant``) and the
hysteresis preset it names with the same rules, and the header has no observer
(``--no-observer``: ``PZ_GEN_HAVE_OBSERVER 0``).

Every number is written as the exact double the host would pass to cffi, cast to
``pz_real``: the compiler then performs the same double -> float rounding as the host's
float32 build, so target and host start from bit-identical parameters.

Usage: gen_params.py --rate-hz 10000 --params build/params.json -o build/params_gen.h
       gen_params.py --rate-hz 10000 [--controller PATH] --no-observer -o build/params_gen.h
The output file is rewritten only if its content changes (make does not rebuild needlessly).
"""

from __future__ import annotations

import argparse
import math
import sys
import tomllib
from pathlib import Path

REPO = Path(__file__).resolve().parents[3]
CONFIG = REPO / "config"
U_ABS_MAX = 80.0
MRC_MAX_ELEMENTS = 8


def _resolve(kind: str, name: str) -> Path:
    p = Path(name)
    if p.suffix == ".toml" and p.exists():
        return p
    p = CONFIG / kind / f"{name}.toml"
    if not p.exists():
        raise SystemExit(f"gen_params: no {kind} preset {name!r} ({p})")
    return p


def _load(path: Path) -> dict:
    with open(path, "rb") as f:
        return tomllib.load(f)


def _nominal_plant(name: str):
    """The plant through the one plant loader, ``piezoctl_core.plant`` (standard library
    only, so it is imported from the source tree when the packages are not installed)."""
    try:
        from piezoctl_core.plant import PlantParams
    except ImportError:
        sys.path.insert(0, str(REPO / "core_py" / "src"))
        from piezoctl_core.plant import PlantParams
    try:
        return PlantParams.from_preset(name)
    except (OSError, ValueError) as exc:
        raise SystemExit(f"gen_params: {exc}") from None


def load_standalone(controller: str, Ts: float) -> dict:
    """The subset of IcsmcParams.from_toml the header needs, with tomllib only."""
    root = _load(_resolve("controllers", controller))
    head = root["controller"]
    if head.get("kind") != "icsmc":
        raise SystemExit("gen_params: controller.kind must be 'icsmc'")
    plant = _nominal_plant(head["nominal_plant"])
    c = [float(v) for v in root["manifold"]["c"]]
    if len(c) != 5 or c[3] == 0:
        raise SystemExit("gen_params: manifold.c needs 5 numbers with c4 != 0")
    b, g = root["bounds"], root["gains"]
    hyst = root.get("hysteresis_estimate", {})
    out = root.get("output", {})
    mrc = None
    if hyst.get("enabled", True):
        h = _load(_resolve("hysteresis", hyst["preset"]))["hysteresis"]
        beta = [float(v) for v in h["beta"]]
        e_rc = [float(v) for v in h["e_rc"]]
        if len(beta) != len(e_rc) or len(beta) > MRC_MAX_ELEMENTS:
            raise SystemExit("gen_params: hysteresis beta/e_rc lengths")
        mrc = dict(beta=beta, e_rc=e_rc, gamma=float(h.get("gamma", 0.0)),
                   h_p=plant.h_p, area=plant.area)
    u_limit = float(out.get("u_limit", U_ABS_MAX))
    if not 0 < u_limit <= U_ABS_MAX:
        raise SystemExit("gen_params: output.u_limit must be in (0, 80]")
    return dict(
        Ts=Ts, phi_l=plant.phi_l, c=c, cb_bar=c[3] / plant.L,
        alpha_bar=[float(v) for v in b["alpha_bar"]],
        alpha_sup=[float(v) for v in b["alpha_sup"]],
        delta=[float(v) for v in g["delta"]],
        beta_bar=float(b["beta_bar"]), beta_sup=float(b["beta_sup"]),
        gamma_bar=float(b["gamma_bar"]), gamma_sup=float(b["gamma_sup"]),
        gamma_inf=float(b["gamma_inf"]), delta_d=float(g["delta_d"]),
        lam=float(g["lambda"]), u_limit=u_limit,
        antiwindup=bool(out.get("antiwindup", True)), mrc=mrc,
        name=str(head.get("name", "icsmc")),
    )


def load_params(path: str, rate_hz: float) -> tuple[dict, str, dict | None]:
    """The host's parameters (``python -m piezoctl.firmware_defaults``): controller, its
    source, observer (None when the host left it out)."""
    import json

    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise SystemExit(f"gen_params: --params {path}: {exc}") from None
    if doc.get("rate_hz") != rate_hz:
        raise SystemExit(f"gen_params: --params {path} is for {doc.get('rate_hz')!r} Hz, "
                         f"not --rate-hz {rate_hz!r}")
    return doc["controller"], doc["controller_source"], doc["observer"]


def _num(v: float) -> str:
    if math.isinf(v):
        return "PZ_GEN_INF" if v > 0 else "(-PZ_GEN_INF)"
    if math.isnan(v):
        raise SystemExit("gen_params: NaN parameter")
    return f"(pz_real){v!r}"


def _arr(vals: list[float], n: int) -> str:
    vals = list(vals) + [0.0] * (n - len(vals))
    return "{" + ", ".join(_num(v) for v in vals) + "}"


def _mrc(m: dict | None) -> str:
    if m is None:
        return "{0u, {0}, {0}, (pz_real)0.0, (pz_real)1.0, (pz_real)1.0}"
    return (f"{{\n        {len(m['beta'])}u,\n"
            f"        {_arr(m['beta'], MRC_MAX_ELEMENTS)},\n"
            f"        {_arr(m['e_rc'], MRC_MAX_ELEMENTS)},\n"
            f"        {_num(m['gamma'])}, {_num(m['h_p'])}, {_num(m['area'])}\n    }}")


def _mat(rows: list[list[float]]) -> str:
    return "{\n        " + ",\n        ".join(_arr(r, len(r)) for r in rows) + "}"


def render_observer(o: dict | None) -> str:
    if o is None:
        return "#define PZ_GEN_HAVE_OBSERVER 0\n"
    return f"""#define PZ_GEN_HAVE_OBSERVER 1
#define PZ_GEN_OBSERVER_NAME "{o['name']}"

/* Observer {o['name']} ({o['kind']}), designed for Ts by piezoctl.observer; matrices in
 * scaled coordinates (pz_observer.h). Slowest prior-error pole |z| = {o['poles']:.4f}. */
static const pz_observer_params_t pz_default_observer_params = {{
    .x_scale = {_arr(o['x_scale'], 4)},
    .y_scale = {_arr(o['y_scale'], 3)},
    .ad_delta = {_mat(o['ad_delta'])},
    .bd = {_arr(o['bd'], 4)},
    .c = {_mat(o['c'])},
    .l = {_mat(o['l'])},
    .channel_mask = {o['channel_mask']}u,
    .use_mrc = {1 if o['mrc'] is not None else 0}u,
    .mrc = {_mrc(o['mrc'])},
}};
"""


def render(p: dict, rate_hz: float, source: str, obs: dict | None = None) -> str:
    m = p["mrc"]
    mrc = _mrc(m)
    return f"""/* GENERATED by controller_c/firmware/tools/gen_params.py -- do not edit.
 * controller: {p['name']} ({source})
 * observer: {obs['name'] if obs else 'none'}
 * rate: {rate_hz!r} Hz (Ts = 1 / rate)
 */
#ifndef PZ_PARAMS_GEN_H
#define PZ_PARAMS_GEN_H

#include "pz/pz_icsmc.h"
#include "pz/pz_observer.h"

#define PZ_GEN_RATE_HZ {rate_hz!r}
#define PZ_GEN_CONTROLLER_NAME "{p['name']}"
#define PZ_GEN_INF ((pz_real)__builtin_inf())

static const pz_icsmc_params_t pz_default_params = {{
    .Ts = {_num(p['Ts'])},
    .phi_l = {_num(p['phi_l'])},
    .c = {_arr(p['c'], 5)},
    .cb_bar = {_num(p['cb_bar'])},
    .alpha_bar = {_arr(p['alpha_bar'], 4)},
    .alpha_sup = {_arr(p['alpha_sup'], 4)},
    .delta = {_arr(p['delta'], 4)},
    .beta_bar = {_num(p['beta_bar'])},
    .beta_sup = {_num(p['beta_sup'])},
    .gamma_bar = {_num(p['gamma_bar'])},
    .gamma_sup = {_num(p['gamma_sup'])},
    .gamma_inf = {_num(p['gamma_inf'])},
    .delta_d = {_num(p['delta_d'])},
    .lambda = {_num(p['lam'])},
    .u_limit = {_num(p['u_limit'])},
    .use_fhat = {1 if m is not None else 0}u,
    .antiwindup = {1 if p['antiwindup'] else 0}u,
    .mrc = {mrc},
}};

{render_observer(obs)}
#endif /* PZ_PARAMS_GEN_H */
"""


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controller", default="icsmc_paper",
                    help="preset name in config/controllers or a .toml path")
    ap.add_argument("--rate-hz", type=float, default=10000.0)
    ap.add_argument("--params", default=None,
                    help="the host's parameters (python -m piezoctl.firmware_defaults -o FILE)")
    ap.add_argument("--standalone", action="store_true",
                    help="the tomllib reader for the controller (the default without --params)")
    ap.add_argument("--observer", default="paper_kalman",
                    help="preset name in config/observers or a .toml path")
    ap.add_argument("--no-observer", action="store_true",
                    help="omit the observer parameters (PZ_GEN_HAVE_OBSERVER 0)")
    ap.add_argument("-o", "--output", required=True)
    a = ap.parse_args(argv)
    if not a.rate_hz > 0:
        raise SystemExit("gen_params: --rate-hz must be > 0")
    Ts = 1.0 / a.rate_hz
    obs = None
    if a.params is not None and not a.standalone:
        p, source, obs = load_params(a.params, a.rate_hz)
    else:
        p, source = load_standalone(a.controller, Ts), "tomllib reader"
    if a.no_observer:
        obs = None
    elif obs is None:
        raise SystemExit("gen_params: the observer design comes from the host (numpy + scipy): "
                         "pass --params FILE from `python -m piezoctl.firmware_defaults`, "
                         "or --no-observer")
    text = render(p, a.rate_hz, source, obs)
    out = Path(a.output)
    if not out.exists() or out.read_text() != text:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
