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
    """Install :func:`_stop` for SIGINT and SIGTERM (unless they are ignored), import the CLI,
    restore the handlers and run it; returns the exit status."""
    previous = {}
    for number in (signal.SIGINT, signal.SIGTERM):
        if signal.getsignal(number) is not signal.SIG_IGN:  # ignored (a background job): kept
            previous[number] = signal.signal(number, _stop)
    from catheter_prbm.cli import main as run

    for number, handler in previous.items():
        signal.signal(number, handler)
    return run()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
