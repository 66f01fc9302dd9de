"""``python -m ahfd``: the ``ahfd`` command line (it belongs to the top layer, ``cli``)."""

if __name__ == "__main__":
    import os
    import signal
    import sys

    def _stopped(signum: int, frame: object) -> None:
        # Ctrl-C or SIGTERM while the command line is imported: one line, no traceback
        # (cli.main installs the handlers of the run itself).
        code = 143 if signum == signal.SIGTERM else 130
        sys.stderr.write(f"ahfd: error: {'terminated' if code == 143 else 'interrupted'}\n")
        sys.stderr.flush()
        os._exit(code)

    signal.signal(signal.SIGTERM, _stopped)
    signal.signal(signal.SIGINT, _stopped)
    import cli

    signal.signal(signal.SIGINT, signal.default_int_handler)
    cli.main()
