"""The one family of errors RUIG raises at its public boundaries.

Every error is a :class:`RUIGError`; command-line programs print ``str(err)`` as one line
and exit non-zero instead of showing a traceback.
"""

from __future__ import annotations

from collections.abc import Iterable


class RUIGError(Exception):
    """Base class of all user-facing RUIG errors."""


class UnknownNameError(RUIGError, KeyError):
    """A name (water type, camera, ...) that is not one of the valid choices."""

    def __init__(self, kind: str, name: object, choices: Iterable[str]):
        self.kind, self.name, self.choices = kind, name, tuple(choices)
        super().__init__(f"unknown {kind} {name!r}; valid choices: {', '.join(self.choices)}")

    def __reduce__(self):
        return (type(self), (self.kind, self.name, self.choices))

    def __str__(self) -> str:  # KeyError would quote the whole message
        return self.args[0]


class InvalidParameterError(RUIGError, ValueError):
    """A numeric parameter outside its physical domain (negative depth, NaN range, ...)."""


class _FileProblem(RUIGError):
    """An error about one file: ``"{path}: {problem}"``."""

    def __init__(self, path: object, problem: str):
        self.path, self.problem = path, problem
        super().__init__(f"{path}: {problem}")

    def __reduce__(self):  # picklable across worker processes (the default passes one argument)
        return (type(self), (self.path, self.problem))

    def __str__(self) -> str:  # OSError would format its own (errno, strerror)
        return f"{self.path}: {self.problem}"


class InputFileError(_FileProblem, ValueError):
    """A file that cannot be used: unreadable, corrupt, wrong unit, mismatched sizes."""


class OutputFileError(_FileProblem, OSError):
    """An output that cannot be written: read-only or full filesystem, no permission."""
