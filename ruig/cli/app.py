"""What every RUIG command-line program shares: config location and user-error handling."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable

from ruig.errors import RUIGError
from ruig.memory import retain_freed_memory

#: Hydra search path of the configs shipped inside the package (``conf/`` in the source tree).
CONFIG_PATH = "pkg://ruig.conf"


def report_user_errors(prog: str) -> Callable:
    """Decorate a Hydra task so a :class:`RUIGError` prints one line and exits with status 2."""

    def wrap(task: Callable) -> Callable:
        @functools.wraps(task)
        def run(*args, **kwargs):
            retain_freed_memory()
            try:
                return task(*args, **kwargs)
            except RUIGError as err:
                print(f"{prog}: error: {err}", file=sys.stderr)
                sys.exit(2)

        return run

    return wrap


def exit_if_failed(prog: str, failures: list[str], what: str) -> None:
    """End of a batch command: one summary line on stderr and exit status 1 if any failed."""
    if failures:
        print(f"{prog}: error: {len(failures)} {what} failed: " + "; ".join(failures), file=sys.stderr)
        sys.exit(1)
