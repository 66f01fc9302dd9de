"""One exception family for the whole project.

Every error raised at an API boundary derives from :class:`AHFDError` and says
what was wrong and what to change.
"""

from __future__ import annotations

__all__ = ["AHFDError", "InvalidImageError", "InvalidMaskError", "InvalidParameterError", "OutputError"]


class AHFDError(Exception):
    """Base class of every error this project raises on purpose."""


class InvalidImageError(AHFDError, ValueError):
    """An input image cannot be used (dtype, shape, size or non-finite values)."""


class InvalidMaskError(AHFDError, ValueError):
    """A detection mask does not fit the image it belongs to."""


class InvalidParameterError(AHFDError, ValueError):
    """A configuration field is outside its valid range."""


class OutputError(AHFDError):
    """An output path cannot be written (exists, is an input, a folder, or I/O failed)."""
