"""The attlog error family: every failure a user can cause is one of these.

::

    AttlogError                  base; the CLI prints it as one `attlog: error: …` line, exit 1
    ├── InputError               a log or table cannot be read (file, line or byte offset, column or key)
    │   (LogFormatError)         the same class under its older name
    ├── ConfigError              a setting is malformed or out of range (file, key): a config,
    │   │                        calibration, device profile or layout file, or an option's value
    │   └── OptionError          a command-line option's value no run could take (a usage error, exit 2)
    ├── CalibrationError         a calibration cannot be computed from the data given
    └── NothingToTune            --tune finds nothing to tune against (no accel+mag update, a noise of 0)

Each class takes its message and, as keywords, the context a user needs to find the fault; the
context is kept as attributes and written in front of the message, so that ``str(exc)`` is one
line such as ``flight.csv: line 12: column gx: not a number``. An error raised with the
context already written into its message (the older style) prints that message as it is.
The CLI prints ``str(exc)`` on one line, or the class name when it is empty.

Anything else that escapes the library (a ValueError, KeyError, TypeError …) is a bug of
attlog, and the CLI says so: it is never reported as bad input. Wrong arguments to internal
functions still raise ValueError or TypeError, as Python code expects.
"""
from __future__ import annotations

from typing import Any, Optional


def _one_line(text: str) -> str:
    return "; ".join(part.strip() for part in str(text).splitlines() if part.strip())


def _rebuild(cls: type, args: tuple, state: dict) -> "AttlogError":
    exc = cls.__new__(cls)
    Exception.__init__(exc, *args)
    exc.__dict__.update(state)
    return exc


class AttlogError(Exception):
    """Base of every error attlog raises on purpose; the CLI prints it as one line.

    ``message`` is the bare description; ``str(exc)`` adds the context (subclasses) in front."""

    def __init__(self, message: str = "", *args: Any) -> None:
        self.message = str(message)
        super().__init__(self.message, *args)

    def context(self) -> list[str]:
        """The context of the error, outermost first (the file before the line before the key)."""
        return []

    def __reduce__(self) -> tuple:
        # keeps the context across processes (batch workers): pickle would call cls(*args) only
        return _rebuild, (type(self), self.args, self.__dict__)

    def __str__(self) -> str:
        where = self.context()
        if not where:
            return self.message  # as raised, as before the context fields
        return ": ".join([*where, _one_line(self.message)] if self.message else where)


class InputError(AttlogError):
    """A log or table cannot be read (unknown format, missing columns, no usable samples, a
    damaged record): ``file``, and where in it ``line`` (1-based) or ``offset`` (bytes), and
    the ``column`` or ``key`` concerned, when known."""

    def __init__(self, message: str = "", *, file: Optional[Any] = None, line: Optional[int] = None,
                 offset: Optional[int] = None, column: Optional[str] = None, key: Optional[str] = None) -> None:
        self.file = None if file is None else str(file)
        self.line, self.offset, self.column, self.key = line, offset, column, key
        super().__init__(message)

    def context(self) -> list[str]:
        out = []
        if self.file:
            out.append(self.file)
        if self.line is not None:
            out.append(f"line {self.line}")
        if self.offset is not None:
            out.append(f"byte {self.offset}")
        if self.column is not None:
            out.append(f"column {self.column}")
        if self.key is not None:
            out.append(f"key {self.key}")
        return out


#: The older name of InputError (one class: ``except LogFormatError`` catches every InputError).
LogFormatError = InputError


class ConfigError(AttlogError):
    """A setting is malformed or out of range: in a configuration, calibration, profile or
    layout ``file`` (None for a value given on the command line or to the Python API), under
    ``key`` (e.g. ``[filter] tilt_noise_deg_rthz``)."""

    def __init__(self, message: str = "", *, file: Optional[Any] = None, key: Optional[str] = None) -> None:
        self.file = None if file is None else str(file)
        self.key = key
        super().__init__(message)

    def context(self) -> list[str]:
        return [c for c in (self.file, self.key) if c]


class OptionError(ConfigError):
    """A value given as a command-line option (or the Python keyword of one) that no run could
    take: ``option`` names it as the CLI's usage line does (``'--init'``, ``'-o' / '--output'``).
    The CLI reports it as a usage error (exit 2)."""

    def __init__(self, message: str = "", *, option: str) -> None:
        self.option = option
        super().__init__(message, key=option)


class CalibrationError(AttlogError):
    """A calibration cannot be computed from the given data (no still period, too few
    orientations, a WMM check that cannot run)."""


class NothingToTune(AttlogError):
    """``--tune`` (attlog.estimation.tuning.tune) has nothing to tune: the log gives no
    accel+mag update, or a setting to tune is 0 in the config. A run goes on untuned and says
    why; any other error while tuning is not caught."""


def internal_error_message(exc: BaseException) -> str:
    """The one line that reports `exc`, an exception attlog did not raise on purpose, as a bug
    of attlog (what the CLI prints after ``attlog: error: ``)."""
    text = _one_line(str(exc)) or type(exc).__name__
    return (f"internal error ({type(exc).__name__}: {text}); "
            "please report it (ATTLOG_DEBUG=1 shows the traceback)")


__all__ = ["AttlogError", "CalibrationError", "ConfigError", "InputError", "LogFormatError", "NothingToTune", "OptionError",
           "internal_error_message"]
