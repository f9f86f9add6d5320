"""``piezoctl serve EXPERIMENT --transport SPEC|inproc | --target PORT [--port N]``: a bench
server with a browser scope and a Python client (docs/serve.md)."""

from __future__ import annotations

import argparse
import ipaddress
import json
import os
import secrets
import sys
from pathlib import Path

from piezoctl_core.config import ConfigError

from piezoctl.commands._common import add_command, setup_logging

HELP = "serve one bench: a browser scope, start/stop, parameters, records (docs/serve.md)"
DESCRIPTION = (
    "Owns one bench (the inproc emulator or one over a link) and runs the experiment's loop "
    "as `piezoctl run` does (the Python reference loop, in its own thread: the loop never "
    "waits on a client). Serves a page (scope with pan, zoom, pause, trigger; parameters; "
    "start and stop; metrics; record download) and a JSON/WebSocket API (piezoctl.client). "
    "Listens on 127.0.0.1 unless --host ADDR --allow-remote --token-file FILE. Changing "
    "anything needs the token (in --token-file, default OUT/serve.token) and the control "
    "lease, held by one client at a time. During a run the controlling client changes the "
    "reference's amplitude, offset and frequency, controller.u_limit (down) and the law's "
    "gains.lambda / gains.delta_d live: the loop takes each at a sample boundary, reads it "
    "back and records it in log.meta.json (live_changes); with [learning] the loop runs "
    "the learning feedforward, which the client freezes, unfreezes or resets (at the next "
    "period boundary) the same way; other parameters are taken "
    "between runs. Each run writes OUT/runNNN (log.parquet, "
    "log.meta.json, metrics.json, plot.png, as run). --target PORT instead serves the "
    "target servo (as piezoctl target run --port PORT: upload read back, arm, the "
    "recorder's records live, stop with the ramp to 0 V, the state the servo's own, the "
    "fault in words); the servo takes parameters only while idle (read back from it), and "
    "its learning reset between runs. SIGINT, SIGTERM or SIGHUP stop the "
    "server: a run under way is ramped to 0 V and its files written (exit 130, 143, 129)."
)

_LOOPBACK = ("localhost",)


def _is_loopback(host: str) -> bool:
    if host in _LOOPBACK:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _token(args: argparse.Namespace, out: Path) -> tuple[str, Path]:
    """The control token: read from --token-file, else a new one written there (0600)."""
    path = Path(args.token_file) if args.token_file else out / "serve.token"
    if args.token_file and path.is_file():
        tok = path.read_text(encoding="utf-8").strip()
        if len(tok) < 16 or any(c.isspace() for c in tok):
            raise ConfigError("--token-file", None, f"{str(path)!r}: the token must be at "
                              f"least 16 characters without spaces, got {len(tok)}")
        return tok, path
    tok = secrets.token_urlsafe(24)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(tok + "\n")
    return tok, path


def cmd_serve(args: argparse.Namespace) -> int:
    """Run ``piezoctl serve``; returns the exit code (:mod:`piezoctl.exitcodes`)."""
    from piezoctl.commands.run import check_transport_spec
    from piezoctl.exitcodes import EXIT_CONFIG

    if (args.transport is None) == (args.target is None):
        raise ConfigError("--transport", None, "give --transport SPEC|inproc (a bench) or "
                          "--target PORT (the target servo), one of them"
                          + (f": got --target {args.target!r} too" if args.target else ""))
    if args.target is not None:
        bad = [o for o, v in (("--bench", args.bench), ("--seed", args.seed),
                              ("--watchdog-ms", args.watchdog_ms)) if v is not None]
        if args.clock != "lockstep":
            bad.append("--clock")
        if bad:
            raise ConfigError(bad[0], None, "does not apply to --target (the servo's "
                              "loop is paced by its own front end)"
                              + (f"; nor do {', '.join(bad[1:])}" if bad[1:] else ""))
    else:
        check_transport_spec(args.transport)
    if not _is_loopback(args.host):
        if not args.allow_remote:
            raise ConfigError("--host", None, f"{args.host!r} is not a loopback address: "
                              "add --allow-remote (and --token-file FILE) to listen there")
        if not args.token_file or not Path(args.token_file).is_file():
            raise ConfigError("--token-file", None, "listening on " + repr(args.host) +
                              " needs --token-file FILE with a token of your own (at least "
                              "16 characters)")
    if not 0 <= args.port <= 65535:
        raise ConfigError("--port", None, f"{args.port}: not a port number (0..65535)")
    ct = args.connect_timeout
    if not (ct >= 0 and ct <= 600):
        raise ConfigError("--connect-timeout", None, f"{ct!r}: must be in [0, 600] seconds")
    bench_opt = args.bench
    if args.transport == "inproc" and bench_opt not in (None, "ideal", "realistic") and \
            not (str(bench_opt).endswith(".toml") and Path(bench_opt).is_file()):
        raise ConfigError("--bench", None, f"{bench_opt!r} is not one of ideal, realistic "
                          "or an existing FILE.toml with a [bench] table")
    from piezoctl_emulator.options import bench_options_given

    given = bench_options_given(args, ("seed", "watchdog_ms"))
    if given and args.transport not in ("inproc", None):
        raise ConfigError(given[0], None, f"{', '.join(given)} apply to --transport inproc "
                          "only (the emulator process takes the same options)")
    lt = args.link_timeout
    if lt is not None and not (lt > 0 and lt <= 60):
        raise ConfigError("--link-timeout", None, f"{lt!r}: must be in (0, 60] seconds")
    from piezoctl.serve import serve_forever
    from piezoctl.serve.app import Server
    from piezoctl.serve.session import BenchSession

    name = Path(str(args.experiment)).stem
    out = Path(args.out) if args.out else Path("runs") / f"{name}_serve"
    if args.target is not None:
        from piezoctl.engines.remote import RemoteError
        from piezoctl.engines.target import TargetError
        from piezoctl.exitcodes import EXIT_DEVICE, EXIT_LINK
        from piezoctl.link.transport import LinkError
        from piezoctl.serve.target import TargetSession

        try:  # opens the port, uploads the experiment (read back)
            session: BenchSession = TargetSession(args.experiment, args, out)
        except (LinkError, OSError) as exc:
            print(f"piezoctl: error: --target {args.target}: {exc}", file=sys.stderr)
            return EXIT_LINK
        except (TargetError, RemoteError) as exc:
            print(f"piezoctl: error: --target {args.target}: {exc}", file=sys.stderr)
            return EXIT_DEVICE
    else:
        session = BenchSession(args.experiment, args, out)  # validates the experiment, --set
    if args.transport == "inproc":
        from piezoctl_emulator.options import make_bench

        try:
            make_bench(session.exp, args, args.clock, link_timeout=False)
        except ValueError as exc:
            raise ConfigError("--bench", None, str(exc)) from None
    token, token_path = _token(args, out)
    setup_logging(out, args.verbose)
    server = Server(session, token, args.host, args.port, public=not _is_loopback(args.host))

    def ready() -> None:
        url = f"http://{args.host}:{server.port}/"
        (out / "serve.json").write_text(json.dumps({"url": url, "port": server.port,
                                                    "pid": os.getpid(),
                                                    "token_file": str(token_path)}) + "\n")
        where = f"target {args.target}" if args.target else f"{args.transport}, {args.clock}"
        print(f"serving {session.exp.name} ({where}) on {url}\n"
              f"  control token: {token_path} (open {url}#token=<the token> to control)\n"
              f"  runs: {out}/runNNN; Ctrl-C stops (a run under way ramps to 0 V)",
              flush=True)

    try:
        code = serve_forever(server, ready)
    except OSError as exc:  # the port is taken, the address is not ours
        print(f"piezoctl: error: --port {args.port} on {args.host}: {exc.strerror or exc}",
              file=sys.stderr)
        return EXIT_CONFIG
    st = session.state()
    if not args.quiet:
        print(f"server stopped: {session.run_id} run(s); last: {st['state']}"
              + (f" ({st['reason']})" if st.get("reason") else ""))
    return code


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Register ``serve``."""
    from piezoctl import cli_lab

    s = add_command(subparsers, "serve", cmd_serve, help=HELP, description=DESCRIPTION)
    s.add_argument("experiment", help="experiment TOML file or preset name")
    s.add_argument("--transport", default=None, metavar="SPEC",
                   help="serial:PATH|URL[@BAUD] | can[:IFACE:CHANNEL[@BITRATE]] | inproc "
                   "(as piezoctl run); or --target")
    s.add_argument("--target", metavar="PORT", default=None,
                   help="serve the target servo on PORT instead (as piezoctl target run "
                   "--port: /dev/ttyACM0[@BAUD], /dev/pts/N, socket://127.0.0.1:PORT); "
                   "--link-timeout is then its answer timeout (default 2 s)")
    s.add_argument("--connect-timeout", type=float, default=0.0, metavar="S",
                   help="--target: keep retrying to open the port this long (default 0)")
    s.add_argument("--port", type=int, default=8765, help="TCP port (default 8765; 0: any "
                   "free one, printed and written to OUT/serve.json)")
    s.add_argument("--host", default="127.0.0.1", metavar="ADDR",
                   help="address to listen on (default 127.0.0.1); another one needs "
                   "--allow-remote and --token-file")
    s.add_argument("--allow-remote", action="store_true",
                   help="allow --host beyond loopback (then reading needs the token too)")
    s.add_argument("--token-file", metavar="FILE",
                   help="the control token: read from FILE, or a new one written there "
                   "(mode 0600; default OUT/serve.token, new at each start)")
    s.add_argument("--clock", choices=["lockstep", "realtime"], default="lockstep",
                   help="as piezoctl run")
    s.add_argument("--link-timeout", type=float, default=None, metavar="S",
                   help="as piezoctl run")
    s.add_argument("--front-end", choices=["host", "target"], default="host",
                   help="the front end whose tip range bounds the reference, and whose "
                   "ranges the verdict's out of range flag uses (as piezoctl run)")
    s.add_argument("--observer", help="observer preset (default: the experiment's, else "
                   "paper_kalman)")
    s.add_argument("--out", metavar="DIR", help="folder of the runs (default "
                   "runs/<name>_serve)")
    s.add_argument("--bench", metavar="ideal|realistic|FILE.toml|LABEL",
                   help="as piezoctl run")
    from piezoctl_emulator.options import add_bench_arguments

    add_bench_arguments(s, note="; --transport inproc only (as piezoctl-emulator)",
                        bench=False, link_timeout=False)
    cli_lab.add_experiment_options(s)
    cli_lab.add_output_options(s)
    return s
