"""One module per ``piezoctl`` subcommand, each with an ``add_parser(subparsers)`` hook.

``piezoctl.cli`` is the thin dispatcher: it builds the parser from :data:`COMMANDS` in this
order and maps errors to the exit codes of :mod:`piezoctl.exitcodes`.
"""

from __future__ import annotations

#: Subcommand name -> its module (each has ``add_parser(subparsers)``), in ``--help`` order.
MODULES: dict[str, str] = {
    "sim": "piezoctl.commands.sim",
    "run": "piezoctl.commands.run",
    "robust": "piezoctl.commands.robust",
    "design": "piezoctl.commands.design",
    "report": "piezoctl.commands.report",
    "sweep": "piezoctl.commands.sweep",
    "target": "piezoctl.commands.target",
    "identify": "piezoctl.commands.identify",
    "frf": "piezoctl.commands.frf",
    "learn": "piezoctl.commands.learn",
    "serve": "piezoctl.commands.serve",
}
COMMANDS: tuple[str, ...] = tuple(MODULES)
