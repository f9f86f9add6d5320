"""The exit codes of every ``piezoctl`` command (one table, printed in each ``--help``)."""

from __future__ import annotations

#: Completed; the closed loop is stable and settled (or the command has no verdict).
EXIT_OK = 0
#: An internal error: an uncaught exception (a bug; please report it with the traceback);
#: for ``design`` (issue 15 fixes it at 1): the design fails its rate/box check, not written.
EXIT_INTERNAL = 1
#: Usage or configuration error: one line naming the file and the field, nothing written.
EXIT_CONFIG = 2
#: Link error (run): the bench stopped answering, a lost or unopenable port.
EXIT_LINK = 3
#: Sensor fault (run): a NaN, out-of-range or stale measurement.
EXIT_SENSOR = 4
#: Device or controller fault (run): a fault frame, the watchdog, a C fault status.
EXIT_DEVICE = 5
#: Unstable: the simulated loop diverged (sim), a corner's linearized loop is unstable
#: (robust).
EXIT_UNSTABLE = 6
#: Saturated: the command sits at the voltage limit over the end of the run (sim), a
#: linearly stable corner rides the rails in its nonlinear run (robust).
EXIT_SATURATED = 7
#: Not settled: stable, but the error has not settled by the end of the run (robust).
EXIT_NOT_SETTLED = 8
#: Degraded (run, target run): the loop ran, but it lost more samples than
#: :data:`piezoctl.logs.verdict.MISSED_FRACTION_LIMIT` allows, or one gap was longer than
#: :data:`piezoctl.logs.verdict.MISSED_GAP_LIMIT` periods: its data is not a valid record of the law.
EXIT_DEGRADED = 9
#: Noisy (sim, run, robust): the sensor noise through the loop drives the command's noise
#: above :data:`piezoctl.logs.verdict.U_NOISE_LIMIT_V` (a design that amplifies the bench's noise).
EXIT_NOISY = 10
#: Out of range (sim, run, robust): the command's slew exceeded the amplifier's slew rate, or
#: a measured channel (tip, charge, current) left the front end's range.
EXIT_OUT_OF_RANGE = 11
#: Hang-up (SIGHUP: the terminal went away); handled as Ctrl-C: ramp to 0 V, files written.
EXIT_HANGUP = 129
#: Interrupted (Ctrl-C); the output was ramped to 0 V first.
EXIT_INTERRUPT = 130
#: Terminated (SIGTERM, e.g. ``kill`` or a job scheduler); handled as Ctrl-C: ramp, files.
EXIT_TERMINATED = 143
#: The reader of standard output went away (e.g. ``piezoctl --help | head``): 128 + SIGPIPE,
#: what a shell reports for a command killed by a broken pipe; nothing else is printed.
EXIT_BROKEN_PIPE = 141

TABLE: tuple[tuple[int, str], ...] = (
    (EXIT_OK, "ok: completed, the loop stable and settled"),
    (EXIT_INTERNAL, "internal error (a bug: please report the traceback); design: the design "
                    "fails its check and is not written"),
    (EXIT_CONFIG, "usage or config error: one line naming file and field, nothing written"),
    (EXIT_LINK, "link error (run, target run)"),
    (EXIT_SENSOR, "sensor fault (run; target run: a channel out of range or NaN, the front "
                  "end silent)"),
    (EXIT_DEVICE, "device or controller fault (run, target run)"),
    (EXIT_UNSTABLE, "unstable: sim diverged / robust: a corner linearly unstable"),
    (EXIT_SATURATED, "saturated: the command sits at the voltage limit at the end"),
    (EXIT_NOT_SETTLED, "not settled: stable, but not settled within the run (robust)"),
    (EXIT_DEGRADED, "degraded: more than 1 % of the samples missed, or a gap of more than "
                    "10 periods (run, target run)"),
    (EXIT_NOISY, "noisy: the command's noise from the sensors exceeds the stated limit "
                 "(sim, run, robust)"),
    (EXIT_OUT_OF_RANGE, "out of range: the slew rate or a front-end range exceeded "
                        "(sim, run, robust)"),
    (EXIT_HANGUP, "hang-up (SIGHUP), handled as Ctrl-C: output ramped to 0 V, files written"),
    (EXIT_INTERRUPT, "interrupted (Ctrl-C), output ramped to 0 V"),
    (EXIT_TERMINATED, "terminated (SIGTERM), handled as Ctrl-C: output ramped to 0 V, files "
                      "written"),
    (EXIT_BROKEN_PIPE, "the reader of stdout went away (e.g. output piped into head)"),
)


def epilog() -> str:
    """The table as the epilog of a ``--help``.

    Returns
    -------
    str
    """
    return "exit codes:\n" + "\n".join(f"  {code:<4d} {text}" for code, text in TABLE)
