"""Entry point of the ``catheter-prbm`` command.

The command's modules import NumPy, CasADi and Pinocchio, which takes a few tenths of a second;
a Ctrl-C (or SIGTERM) in that time would print a ``KeyboardInterrupt`` traceback from deep in an
import. This module, outside the package so that importing it imports nothing else, installs a
handler first that exits as the CLI does (130 with one line, 143), then hands over to
:func:`catheter_prbm.cli.main`, which handles signals itself from then on.
"""

from __future__ import annotations

import os
import signal
import sys
from types import FrameType


def _stop(signum: int, frame: FrameType | None) -> None:
    """Exit at once, as the CLI does later (nothing has been written yet): Ctrl-C with one line
    and status 130, SIGTERM quietly with 143."""
    if signum == signal.SIGINT:
        os.write(2, b"catheter-prbm: interrupted; outputs left as they were\n")
    os._exit(128 + signum)


def main() -> int:
    """Install :func:`_stop` for SIGINT and SIGTERM (unless they are ignored), import the CLI
    and run it; returns the exit status. :func:`_stop` stays in place until the CLI installs its
    own handlers (after parsing the options) and is back once they are removed, so that no
    moment of the command is without one; once the command has returned, both signals are
    ignored."""
    for number in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(number) is not signal.SIG_IGN:  # ignored (a background job): kept
            signal.signal(number, _stop)
    from catheter_prbm.cli import main as run

    status = run()
    # The command has ended and its outputs are whole: a signal now has nothing left to stop,
    # and the interpreter's shutdown would restore the default actions (a death by SIGINT
    # instead of the command's status); ignored handlers are left in place by the shutdown.
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, signal.SIG_IGN)
    return status


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
