"""The ``grc`` console script's entry point: a Ctrl-C from this module's first line on is
one line and exit status 130, never a traceback.

The script pip writes imports this module, then calls ``main``. Python's own handler
turns a Ctrl-C into ``KeyboardInterrupt`` wherever it lands; while ``grc.cli.main``
imported click and the command modules (0.13 s, ``python -X importtime``), that was a
traceback and exit status 1 (or death by SIGINT). So ``main``, called right after this
module (which imports only ``os`` and ``signal``) loads, first makes SIGINT end the
process at once, with "interrupted" and 130: nothing has been written yet. ``GrcGroup.invoke`` (``grc.cli.main``) hands
SIGINT back to Python's handler as a command starts, where its own handling (and a
run's, ``grc.run.stop``) takes over.

Before this module runs, the interpreter starts and ``site`` processes the
environment's ``.pth`` files (0.08 s in an editable install's venv): a Ctrl-C there is
Python's to print, and nothing of grc's exists yet to catch it.
"""

import os
import signal


def _early_sigint(signum, frame) -> None:
    os.write(2, b"\ninterrupted\n")
    os._exit(130)  # nothing to clean up: no command has started


def install() -> None:
    """SIGINT ends the process with status 130 (until ``release``)."""
    signal.signal(signal.SIGINT, _early_sigint)


def release() -> None:
    """Give SIGINT back to Python's handler (``KeyboardInterrupt``), if ``install`` set it."""
    if signal.getsignal(signal.SIGINT) is _early_sigint:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def main():
    """The ``grc`` command (``grc.cli.main.main``), imported and parsed under the early handler."""
    install()
    from grc.cli.main import main as grc

    return grc()
