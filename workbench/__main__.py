"""``python -m workbench`` and the ``workbench`` console script (``workbench.__main__:main``).

Its first lines make SIGINT and SIGTERM harmless: from then on a signal is
only recorded, until the CLI's own handlers
(:mod:`workbench.sweeps.interrupts`) take over and honour it like one
received there -- exit status 130 / 143, one line on stderr, an earlier
run's files at the requested paths removed (:mod:`workbench.cli`).  What
remains unguarded is the interpreter's own start: its ``site`` import
(Python reports a SIGINT there as a failed start) and the console script's
import line, before any workbench code has run.
"""

try:
    # The C module, already loaded by the interpreter: ``import signal`` would first build
    # its enums (about a millisecond), and every microsecond here is unguarded.
    import _signal

    #: Signals received before the CLI installed its handlers, in order.
    EARLY_SIGNALS: list[int] = []

    def _record_early(signum, frame):  # noqa: ARG001 - signal API
        EARLY_SIGNALS.append(signum)

    def _install_recorder() -> None:
        for signum in (_signal.SIGINT, _signal.SIGTERM):
            # A SIGINT ignored by whoever started us (a shell's background job) stays ignored.
            if not (signum == _signal.SIGINT and _signal.getsignal(signum) == _signal.SIG_IGN):
                _signal.signal(signum, _record_early)

    _install_recorder()
except KeyboardInterrupt:  # a SIGINT in the microseconds before the recorder took effect
    import sys

    sys.stderr.write("interrupted by SIGINT; stopped\n")
    raise SystemExit(130) from None


def main() -> None:
    """Run the ``workbench`` command line (:func:`workbench.cli.console_main`); never returns."""
    from workbench.cli import console_main

    console_main(EARLY_SIGNALS)


if __name__ == "__main__":
    main()
