"""The stitcher's errors: one family under :class:`ahfd.AHFDError`."""

from __future__ import annotations

from ahfd.errors import AHFDError

__all__ = ["StitchError"]


class StitchError(AHFDError, ValueError):
    """The images cannot be stitched; the message names the images and suggests a fix."""
