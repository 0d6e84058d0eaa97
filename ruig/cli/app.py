"""What every RUIG command-line program shares: config location and user-error handling."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable

from ruig.errors import RUIGError
from ruig.memory import retain_freed_memory

#: Hydra search path of the configs shipped inside the package (``conf/`` in the source tree).
CONFIG_PATH = "pkg://ruig.conf"


def required_values(cfg, keys: tuple[str, ...] = ()) -> None:
    """Refuse a config with a mandatory value (``???``) left unset, or one of ``keys`` set
    to an empty string (``output=`` would otherwise mean the current folder)."""
    from omegaconf import DictConfig, OmegaConf

    if not isinstance(cfg, DictConfig):
        return
    missing = sorted(OmegaConf.missing_keys(cfg))
    empty = [k for k in keys if k not in missing and OmegaConf.select(cfg, k) is not None
             and not str(OmegaConf.select(cfg, k)).strip()]
    if missing or empty:
        key = (missing or empty)[0]
        what = "missing required value" if missing else "empty value"
        raise RUIGError(f"{what} for {', '.join(missing or empty)}: pass {key}=...")


def report_user_errors(prog: str, required: tuple[str, ...] = ()) -> Callable:
    """Decorate a Hydra task so a :class:`RUIGError` prints one line and exits with status 2;
    so does a mandatory value left unset or a ``required`` key given as an empty string."""

    def wrap(task: Callable) -> Callable:
        @functools.wraps(task)
        def run(*args, **kwargs):
            retain_freed_memory()
            try:
                if args:
                    required_values(args[0], required)
                return task(*args, **kwargs)
            except RUIGError as err:
                print(f"{prog}: error: {err}", file=sys.stderr)
                sys.exit(2)
            except Exception as err:  # noqa: BLE001 - only OmegaConf's: a setting that cannot be resolved
                from omegaconf.errors import OmegaConfBaseException

                if not isinstance(err, OmegaConfBaseException):
                    raise
                key = getattr(err, "full_key", None)
                text = str(err).strip().splitlines()[0] if str(err).strip() else err.__class__.__name__
                print(f"{prog}: error: {'setting ' + str(key) + ': ' if key else ''}{text}", file=sys.stderr)
                sys.exit(2)

        return run

    return wrap


def exit_if_failed(prog: str, failures: list[str], what: str) -> None:
    """End of a batch command: one summary line on stderr and exit status 1 if any failed."""
    if failures:
        print(f"{prog}: error: {len(failures)} {what} failed: " + "; ".join(failures), file=sys.stderr)
        sys.exit(1)
