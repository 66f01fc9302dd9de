"""Images bigger than memory: lazy, windowed reading of pyramid levels.

:func:`open_pyramid` opens a file and decodes only the windows asked for: OME-TIFF and pyramidal
TIFF levels through tifffile, tile by tile (or strip by strip); GeoTIFF and COG through rasterio
windows and overviews; a TIFF without (enough of) a pyramid gets its coarser levels built on first
use by streaming row bands of its coarsest level through :class:`infra.halve.Halver`, never holding
that level (kept in memory when small, else in an anonymous temporary file); PNG, JPEG and the
other formats OpenCV reads are decoded whole into :func:`array_pyramid`.

Pixels come as :func:`infra.io.read_image` gives them: ``(h, w)`` grey, ``(h, w, C)`` with 3/4
channels in OpenCV's BGR(A) order. Levels relate as ``cv2.resize`` does (:func:`scale_matrix` of
the sizes' ratio): :meth:`Pyramid.level_to_full`.
"""

from __future__ import annotations

from pathlib import Path

from ahfd.errors import InvalidImageError

from .io import check_file, is_tiff, read_head
from .levels import MIN_SIDE, Pyramid, array_pyramid

__all__ = ["MIN_SIDE", "Pyramid", "array_pyramid", "open_pyramid"]


def open_pyramid(path: str | Path, *, series: int = 0) -> Pyramid:
    """Open an image file for windowed reading of its levels.

    Parameters
    ----------
    path : str or Path
    series : int
        Image of a multi-image TIFF (OME images).

    Returns
    -------
    Pyramid
        TIFF/OME-TIFF: tifffile, tile by tile; GeoTIFF/COG (with rasterio): rasterio windows and
        overviews; levels below the file's coarsest built by streaming on first use; other formats:
        decoded whole (:func:`array_pyramid`). Close it (or use ``with``).

    Raises
    ------
    InvalidImageError
        Naming the file: missing, corrupt, a series it has not.
    MissingExtraError
        A compression that needs ``pip install 'ahfd[tiff]'``.
    """
    from .raster import read_raster

    path = Path(path)
    check_file(path)
    if not is_tiff(read_head(path)):
        if series:
            raise InvalidImageError(f"{path}: series {series} asked for; the file has one image (0)")
        raster = read_raster(path)
        return array_pyramid(raster.pixels, raster.meta, path=path)
    from .tiff_pyramid import open_tiff_pyramid  # tifffile only for TIFFs

    return open_tiff_pyramid(path, series)
