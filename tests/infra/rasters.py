"""Makers of georeferenced and microscopy TIFFs for tests and benchmarks, written by the real tools.

The GeoTIFF is written by rasterio itself and the OME-TIFF pyramid by tifffile itself (not by
:mod:`infra.raster`), so that a reader test is checked against files the other tools made.
Import as ``from tests.infra.rasters import make_geotiff, make_ome_pyramid``.
"""

from __future__ import annotations

from pathlib import Path
from xml.etree import ElementTree

import cv2
import numpy as np
import skimage.data
import tifffile

#: The georeference the made GeoTIFFs carry: UTM zone 33N, 10 m pixels, origin 500 km E, 5000 km N.
EPSG = 32633
TRANSFORM = (10.0, 0.0, 500000.0, 0.0, -10.0, 5000000.0)
#: The pixel size of the made OME-TIFFs.
OME_PIXEL_UM = 0.5


def astronaut_bgr(side: int = 512) -> np.ndarray:
    """``skimage.data.astronaut`` as OpenCV's BGR, ``(side, side, 3)`` uint8."""
    image = cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR)
    return image if side == 512 else cv2.resize(image, (side, side), interpolation=cv2.INTER_AREA)


def make_geotiff(
    path: Path,
    image: np.ndarray | None = None,
    *,
    epsg: int = EPSG,
    transform: tuple[float, ...] = TRANSFORM,
    overviews: tuple[int, ...] = (),
) -> Path:
    """Write ``image`` (default: the camera, grey) as a GeoTIFF with rasterio; BGR stored as RGB bands."""
    import rasterio
    from rasterio.enums import Resampling

    pixels = skimage.data.camera() if image is None else image
    bands = pixels[..., None] if pixels.ndim == 2 else pixels
    if bands.shape[2] in (3, 4):
        bands = np.concatenate([bands[..., 2::-1], bands[..., 3:]], axis=2)
    profile = {
        "driver": "GTiff",
        "width": bands.shape[1],
        "height": bands.shape[0],
        "count": bands.shape[2],
        "dtype": bands.dtype.name,
        "crs": f"EPSG:{epsg}",
        "transform": rasterio.Affine(*transform),
        "tiled": True,
        "blockxsize": 256,
        "blockysize": 256,
        "compress": "deflate",
    }
    if bands.shape[2] == 3:
        profile["photometric"] = "RGB"
    with rasterio.open(path, "w", **profile) as ds:
        ds.write(np.moveaxis(bands, 2, 0))
        if overviews:
            ds.build_overviews(list(overviews), Resampling.average)
    return path


def make_ome_pyramid(
    path: Path, image: np.ndarray | None = None, *, pixel_um: float = OME_PIXEL_UM, levels: int = 3
) -> Path:
    """Write ``image`` (default: astronaut, BGR) as a tiled OME-TIFF pyramid of ``levels`` with tifffile."""
    pixels = astronaut_bgr() if image is None else image
    rgb = pixels.ndim == 3 and pixels.shape[2] in (3, 4)
    data = pixels[..., ::-1] if rgb else pixels
    options = {
        "photometric": "rgb" if rgb else "minisblack",
        "tile": (128, 128),
        "compression": "zlib",
    }
    with tifffile.TiffWriter(path, ome=True) as tw:
        tw.write(
            data,
            subifds=levels - 1,
            metadata={
                "axes": "YXS" if rgb else "YX",
                "PhysicalSizeX": pixel_um,
                "PhysicalSizeXUnit": "µm",
                "PhysicalSizeY": pixel_um,
                "PhysicalSizeYUnit": "µm",
            },
            **options,
        )
        for k in range(1, levels):
            small = cv2.resize(data, None, fx=0.5**k, fy=0.5**k, interpolation=cv2.INTER_AREA)
            tw.write(small, subfiletype=1, **options)
    return path


def ome_pixel_size(path: Path) -> tuple[float, float]:
    """``PhysicalSizeX/Y`` of an OME-TIFF's first image, read with tifffile itself (NaN when absent)."""
    with tifffile.TiffFile(path) as tif:
        xml = tif.ome_metadata
    if xml is None:
        return float("nan"), float("nan")
    pixels = next(e for e in ElementTree.fromstring(xml).iter() if e.tag.endswith("Pixels"))
    return float(pixels.get("PhysicalSizeX", "nan")), float(pixels.get("PhysicalSizeY", "nan"))
