"""Errors of the application infrastructure, in the project's one family (:class:`ahfd.AHFDError`)."""

from __future__ import annotations

from ahfd.errors import AHFDError

__all__ = ["MetadataError", "MissingExtraError", "OutputError"]


class OutputError(AHFDError):
    """An output path cannot be written (exists, is an input, a folder, or I/O failed)."""


class MissingExtraError(AHFDError, ImportError):
    """A feature needs an optional dependency that is not installed; the message names the extra."""


class MetadataError(AHFDError, ValueError):
    """Image metadata (pixel size, georeference) is invalid or cannot follow an operation."""
