"""One exception hierarchy for the whole library.

Every error carries the data a caller needs to react (the offending field, the
valid alternatives, the sample where planning failed). The command line maps
`InputError` to exit code 2 and every other `PlannerError` to exit code 1.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Iterable, Sequence
from typing import Any

SHOWN_CHARS = 200  # longest echo of a user's value in a message
MESSAGE_CHARS = 4000  # longest message the command line prints

# C0/C1 controls (except newline and tab) and the bidirectional-text marks a terminal would obey
_UNSAFE = re.compile("[\x00-\x08\x0b-\x1f\x7f-\x9f\u061c\u200e\u200f\u202a-\u202e\u2066-\u2069]")


def escape_controls(text: str) -> str:
    """`text` with control characters and bidi marks written as escapes (safe on a terminal)."""
    return _UNSAFE.sub(lambda m: repr(m.group())[1:-1] if ord(m.group()) < 0x100 else f"\\u{ord(m.group()):04x}",
                       text)


def shown(value: Any, limit: int = SHOWN_CHARS) -> str:
    """repr(value) for a message: control characters escaped, at most `limit` characters."""
    text = escape_controls(repr(value))
    if len(text) > limit:
        return f"{text[: limit - 20]}... ({len(text)} characters)"
    return text


def close_matches(word: str, choices: Iterable[str], n: int = 3) -> list[str]:
    """Names in `choices` that look like `word` (for did-you-mean messages)."""
    return difflib.get_close_matches(str(word), list(choices), n=n, cutoff=0.5)


class PlannerError(Exception):
    """Base of every error redplan raises on purpose."""


class InputError(PlannerError):
    """Bad input: a task file, a parameter, an argument. CLI exit code 2."""

    def __init__(self, message: str, *, field: str | None = None) -> None:
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}" if field else message)

    def __str__(self) -> str:
        # the field may be filled in by a caller that knows where the value came from
        return f"{self.field}: {self.message}" if self.field else self.message


class UnknownNameError(InputError):
    """A name that does not exist; lists the names that do."""

    def __init__(self, kind: str, name: str, valid: Sequence[str], *, field: str | None = None):
        self.kind = kind
        self.name = name
        self.valid = list(valid)
        close = close_matches(str(name)[:SHOWN_CHARS], self.valid)
        hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
        valid_list = ", ".join(self.valid[:40]) + (" ..." if len(self.valid) > 40 else "")
        super().__init__(f"unknown {kind} {shown(name)}.{hint} Valid: {valid_list}", field=field)


class MissingExtraError(InputError):
    """An optional dependency is needed; says how to install it."""

    def __init__(self, package: str, extra: str, what: str) -> None:
        self.package = package
        self.extra = extra
        super().__init__(
            f"{what} needs the optional package {package!r}; install it with "
            f"pip install 'redplan[{extra}]' (or: pip install {package})"
        )


class CriterionParameterError(InputError):
    """A criterion parameter has the wrong length, sign or value."""

    def __init__(self, criterion: str, parameter: str, message: str) -> None:
        self.criterion = criterion
        self.parameter = parameter
        super().__init__(f"criterion {criterion!r}, parameter {parameter!r}: {message}")


class NotApplicableError(CriterionParameterError):
    """The criterion cannot apply to this robot or task (not a mistake in its parameters)."""


class PlanningError(PlannerError):
    """Planning failed. CLI exit code 1."""

    def __init__(self, message: str, *, sample: int | None = None, time: float | None = None):
        self.sample = sample
        self.time = time
        where = ""
        if sample is not None:
            where = f" (sample {sample}" + (f", t = {time:.6g} s" if time is not None else "") + ")"
        super().__init__(message + where)


class UnreachablePathError(PlanningError):
    """The end-effector path leaves the workspace; names the first bad sample."""


class StepBoundError(PlanningError):
    """The joint path would jump by more than `max_step` [rad] between samples (`samples`:
    the samples after which it does; `largest`: the largest step, rad)."""

    def __init__(self, message: str, *, samples: Sequence[int], max_step: float, largest: float,
                 **kwargs: Any) -> None:
        self.samples = list(samples)
        self.max_step = max_step
        self.largest = largest
        super().__init__(message, **kwargs)


class ClearanceError(PlanningError):
    """A configuration comes closer to an obstacle (or to the robot itself) than the margin:
    `pair` names the link and the obstacle ("link|obstacle" or "link|link"), `distance` [m]."""

    def __init__(self, message: str, *, pair: str, distance: float, **kwargs: Any) -> None:
        self.pair = pair
        self.distance = distance
        super().__init__(message, **kwargs)


class JointMoveError(PlanningError):
    """A program's joint move found no path that keeps the margin; `segment` names it."""

    def __init__(self, message: str, *, segment: str, **kwargs: Any) -> None:
        self.segment = segment
        super().__init__(message, **kwargs)


class SolverError(PlanningError):
    """The NLP solver did not converge to a usable solution."""

    def __init__(self, message: str, *, status: str = "", **kwargs) -> None:
        self.status = status
        super().__init__(message, **kwargs)


class TimingError(PlanningError):
    """Time parameterisation is impossible under the given limits."""

    def __init__(self, message: str, *, joint: str | None = None, **kwargs) -> None:
        self.joint = joint
        super().__init__(message, **kwargs)


class OutputError(InputError):
    """The output destination cannot be written (a bad argument). CLI exit code 2."""


class PlanFileError(InputError):
    """A file given as a plan is not a complete, readable redplan plan. CLI exit code 2."""


class InterruptedRun(PlannerError):
    """The run was interrupted (SIGINT/SIGTERM); nothing was written. CLI exit code 130."""
