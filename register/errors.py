"""The registration's errors: one family under :class:`ahfd.AHFDError`."""

from __future__ import annotations

from ahfd.errors import AHFDError

__all__ = ["RegisterError"]


class RegisterError(AHFDError, ValueError):
    """The inputs cannot be registered as given; the message names them and suggests a fix."""
