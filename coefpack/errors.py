"""Errors a user can act on (the ground floor: every part of coefpack may import this module,
and it imports none of them).

Every error coefpack raises because of the *data* (as opposed to a bug) is a
:class:`CoefpackError`. The CLI prints its message and exits with status 1,
without a traceback; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations


class CoefpackError(Exception):
    """Base class of all user-facing errors (bad data, failed checks)."""


class DataError(CoefpackError):
    """Bad input data, located as precisely as we can: file, line, column.

    Parameters
    ----------
    path : str
        The file (relative to the campaign folder where possible).
    message : str
        What is wrong and what was expected.
    line : int, optional
        1-based line number in the file.
    column : str, optional
        Column (CSV) or key (TOML) name.
    """

    def __init__(self, path: str, message: str, line: int | None = None, column: str | None = None):
        self.path, self.line, self.column, self.reason = str(path), line, column, message
        where = self.path
        if line is not None:
            where += f", line {line}"
        if column is not None:
            where += f", column '{column}'"
        super().__init__(f"{where}: {message}")

    def __reduce__(self):
        # Rebuilt from its parts, so the error crosses process boundaries (a sweep's workers).
        return self.__class__, (self.path, self.reason, self.line, self.column)


class FitError(CoefpackError):
    """A fit that cannot be made from the data given (ill-posed, too few points ...).

    The message names the model (``aero/upwind``, ``foil/rudder`` ...) and says why.
    """

    def __init__(self, model: str, message: str):
        self.model, self.reason = model, message
        super().__init__(f"{model}: {message}")

    def __reduce__(self):
        return self.__class__, (self.model, self.reason)


class PackError(CoefpackError):
    """A pack that fails verification or cannot be read."""


class ModelMissingError(CoefpackError, KeyError):
    """A model the caller asked for is not in the pack; the message says why."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""
