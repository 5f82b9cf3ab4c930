"""Errors of the VPP a user can act on.

All derive from :class:`coefpack.pipeline.errors.CoefpackError`, so the
``coefpack`` CLI prints their message and exits with status 1 (no traceback).
"""

from __future__ import annotations

from coefpack.pipeline.errors import CoefpackError


class VppError(CoefpackError):
    """Base class of the VPP's user-facing errors."""


class BoatFileError(VppError):
    """A boat file that cannot be used; the message names the file, the line (when known) and the key."""

    def __init__(self, path, key: str | None, message: str, *, line: int | None = None):
        self.path, self.key, self.reason, self.line = str(path), key, message, line
        where = self.path + (f", line {line}" if line else "") + (f", key '{key}'" if key else "")
        super().__init__(f"{where}: {message}")


class ModelNeededError(VppError):
    """The pack lacks a model (or a part of one) the VPP needs; the message names it."""

    def __init__(self, model: str, message: str):
        self.model = model
        super().__init__(f"{model}: {message}")


class RangeError(VppError):
    """A sailing condition the pack's validity ranges cannot serve."""
