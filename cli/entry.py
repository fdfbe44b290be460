"""The console script's first module: Ctrl-C is exit 130 from the first line on.

Importing the command's modules (click, numpy, casadi, Pinocchio) takes a good part of a second;
an interrupt there would otherwise end in a traceback from the middle of an import. Until the
command itself starts (`cli.main.handle_errors` hands SIGINT back to Python), an interrupt ends
the process at once with exit 130: nothing has been written by then.
"""

from __future__ import annotations

import os
import signal
from typing import Any

INTERRUPTED = 130


def _interrupted(_signum: int, _frame: Any) -> None:
    os.write(2, b"error: interrupted; no file was written or replaced\n")
    os._exit(INTERRUPTED)


def main() -> None:
    signal.signal(signal.SIGINT, _interrupted)
    from cli.main import main as command

    command()


if __name__ == "__main__":
    main()
