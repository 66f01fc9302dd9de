"""One exception family for the whole project.

Every error raised at an API boundary derives from :class:`AHFDError` and says
what was wrong and what to change. The application layers (``infra``, ``stitch``,
``register``, ``bench``) derive their own errors from it.
"""

from __future__ import annotations

__all__ = ["AHFDError", "InvalidImageError", "InvalidMaskError", "InvalidParameterError"]


class AHFDError(Exception):
    """Base class of every error this project raises on purpose."""


class InvalidImageError(AHFDError, ValueError):
    """An input image cannot be used (dtype, shape, size or non-finite values)."""


class InvalidMaskError(AHFDError, ValueError):
    """A detection mask does not fit the image it belongs to."""


class InvalidParameterError(AHFDError, ValueError):
    """A configuration field is outside its valid range."""
