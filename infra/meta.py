"""What an image file says beside its pixels: physical pixel size, georeference, format, pyramid level.

Pure NumPy (no reader is imported here): the readers in :mod:`infra.tiff` and :mod:`infra.geotiff`
fill these types and :mod:`infra.raster` is the front that reads and writes them.

Conventions: pixel coordinates are OpenCV's, ``(x, y)`` with ``(0, 0)`` the centre of the top-left
pixel; a :class:`Georef` transform is GDAL's, on pixel corners, and :meth:`Georef.pixel_to_map`
adds the half pixel.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import MetadataError

__all__ = [
    "LENGTH_UNITS",
    "Georef",
    "ImageMeta",
    "Raster",
    "length_unit",
    "scale_matrix",
]

#: Length unit (as OME spells it) -> metres. The units a pixel size can be converted between.
LENGTH_UNITS: dict[str, float] = {
    "pm": 1e-12,
    "Å": 1e-10,
    "nm": 1e-9,
    "µm": 1e-6,
    "mm": 1e-3,
    "cm": 1e-2,
    "dm": 1e-1,
    "m": 1.0,
    "km": 1e3,
    "in": 0.0254,
    "ft": 0.3048,
    "ft (US)": 1200 / 3937,
    "yd": 0.9144,
    "mi": 1609.344,
}
#: Other spellings found in files (ImageJ, WKT, TIFF) -> the key of :data:`LENGTH_UNITS`.
_ALIASES = {
    "um": "µm",
    "\u03bcm": "µm",  # Greek mu, not the micro sign
    "micron": "µm",
    "microns": "µm",
    "micrometer": "µm",
    "micrometre": "µm",
    "nanometer": "nm",
    "nanometre": "nm",
    "millimeter": "mm",
    "millimetre": "mm",
    "centimeter": "cm",
    "centimetre": "cm",
    "meter": "m",
    "metre": "m",
    "kilometre": "km",
    "kilometer": "km",
    "inch": "in",
    "inches": "in",
    "foot": "ft",
    "feet": "ft",
    "us survey foot": "ft (US)",
    "foot_us": "ft (US)",
    "angstrom": "Å",
}


def length_unit(name: str | None) -> str | None:
    """The key of :data:`LENGTH_UNITS` for a unit as a file spells it, None when not a length unit."""
    if name is None:
        return None
    text = name.strip()
    if text in LENGTH_UNITS:
        return text
    return _ALIASES.get(text.lower())


def scale_matrix(sx: float, sy: float) -> np.ndarray:
    """``out_to_this`` of an image resized by ``(sx, sy)``, ``cv2.resize``'s convention.

    A pixel ``x_new`` of the resized image lies at ``(x_new + 0.5) / sx - 0.5`` of the original
    (pixel corners scale, centres follow). Also the relation of a pyramid level to level 0.

    Returns
    -------
    ndarray
        ``(3, 3)`` float64.
    """
    return np.array([[1 / sx, 0, 0.5 / sx - 0.5], [0, 1 / sy, 0.5 / sy - 0.5], [0, 0, 1]], np.float64)


_HALF = np.array([[1, 0, 0.5], [0, 1, 0.5], [0, 0, 1]], np.float64)
_UNHALF = np.array([[1, 0, -0.5], [0, 1, -0.5], [0, 0, 1]], np.float64)


def _affine(out_to_this: np.ndarray, what: str) -> np.ndarray:
    """``out_to_this`` normalised to an affine 3x3, or MetadataError naming ``what`` cannot follow."""
    m = np.asarray(out_to_this, np.float64)
    if m.shape != (3, 3) or not np.all(np.isfinite(m)) or m[2, 2] == 0:
        raise MetadataError(f"out_to_this must be a finite 3x3 matrix, got shape {m.shape}")
    m = m / m[2, 2]
    if not np.allclose(m[2, :2], 0.0, atol=1e-12):
        raise MetadataError(
            f"the {what} cannot be carried through a projective (homography) mapping, only an affine one; "
            "write the result on the original grid or without the metadata"
        )
    return m


def _wkt_nodes(text: str) -> list[tuple[str, str, int]]:
    """(keyword, first argument, depth) of every node of a WKT string, in order."""
    nodes: list[tuple[str, str, int]] = []
    depth = 0
    for match in re.finditer(r'([A-Za-z_]+)\s*[\[(]\s*("([^"]*)"|[^,\])]*)|[\])]', text):
        if match.group(1) is None:
            depth -= 1
            continue
        nodes.append((match.group(1).upper(), match.group(3) or match.group(2).strip(), depth))
        depth += 1
    return nodes


def _size_text(size: tuple[float, float], unit: str) -> str:
    """``"0.5 µm"`` or ``"0.5 x 0.25 µm"``; a length in cm or inches below a millimetre in µm (or nm)."""
    px, py = size
    if unit in LENGTH_UNITS and unit not in ("m", "km") and px * LENGTH_UNITS[unit] < 1e-3:
        readable = "µm" if px * LENGTH_UNITS[unit] >= 1e-7 else "nm"
        k = LENGTH_UNITS[unit] / LENGTH_UNITS[readable]
        px, py, unit = px * k, py * k, readable
    text = f"{px:.6g}" if math.isclose(px, py, rel_tol=1e-9) else f"{px:.6g} x {py:.6g}"
    return f"{text} {unit}"


@dataclass(frozen=True)
class Georef:
    """Where an image lies on the Earth: its coordinate reference system and affine geotransform.

    Parameters
    ----------
    crs : str
        The CRS as WKT, as rasterio's ``CRS.to_wkt()`` gives it (read back exactly by
        ``rasterio.crs.CRS.from_wkt``); on writing, anything ``CRS.from_user_input`` takes
        (``"EPSG:32633"``) also works. ``""`` when the file has a geotransform but no CRS.
    transform : tuple of 6 float
        rasterio's ``Affine`` ``(a, b, c, d, e, f)``: map ``x = a*col + b*row + c``,
        ``y = d*col + e*row + f`` with ``col, row`` on pixel corners (GDAL's convention).
    """

    crs: str
    transform: tuple[float, float, float, float, float, float]

    def __post_init__(self) -> None:
        t = tuple(float(v) for v in self.transform)
        if len(t) != 6 or not all(math.isfinite(v) for v in t):
            raise MetadataError(
                f"a geotransform is 6 finite numbers (a, b, c, d, e, f), got {self.transform!r}"
            )
        if abs(t[0] * t[4] - t[1] * t[3]) == 0:
            raise MetadataError(f"the geotransform {t} is singular (zero pixel size)")
        object.__setattr__(self, "transform", t)

    @property
    def matrix(self) -> np.ndarray:
        """``(3, 3)`` float64: pixel corner ``(col, row, 1)`` -> map ``(x, y, 1)``."""
        a, b, c, d, e, f = self.transform
        return np.array([[a, b, c], [d, e, f], [0, 0, 1]], np.float64)

    def pixel_to_map(self, xy: np.ndarray) -> np.ndarray:
        """Map coordinates of pixel positions.

        Parameters
        ----------
        xy : ndarray
            ``(N, 2)`` pixel ``(x, y)``, OpenCV's convention (``(0, 0)`` = centre of the top-left pixel).

        Returns
        -------
        ndarray
            ``(N, 2)`` float64 map ``(x, y)`` in the CRS's units (float64: UTM northings need it).
        """
        p = np.asarray(xy, np.float64).reshape(-1, 2) + 0.5
        m = self.matrix
        return p @ m[:2, :2].T + m[:2, 2]

    def map_to_pixel(self, xy: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`pixel_to_map`: ``(N, 2)`` map -> ``(N, 2)`` float64 pixel (centres)."""
        m = np.linalg.inv(self.matrix)
        p = np.asarray(xy, np.float64).reshape(-1, 2)
        return p @ m[:2, :2].T + m[:2, 2] - 0.5

    @property
    def pixel_size(self) -> tuple[float, float]:
        """Ground size of one pixel along its x and y edges, in :attr:`units`."""
        a, b, _, d, e, _ = self.transform
        return math.hypot(a, d), math.hypot(b, e)

    @property
    def units(self) -> str | None:
        """The CRS's unit as its WKT names it (``"metre"``, ``"degree"``, ``"US survey foot"``), or None."""
        nodes = _wkt_nodes(self.crs)
        units = [(depth, arg) for key, arg, depth in nodes if key in ("UNIT", "LENGTHUNIT", "ANGLEUNIT")]
        if not units:
            return None
        shallowest = min(depth for depth, _ in units)
        top = [arg for depth, arg in units if depth == shallowest]
        # WKT1 puts the projected CRS's unit after the base geographic CRS's: the last one at the top.
        return top[-1]

    @property
    def name(self) -> str:
        """``"EPSG:32633"`` when the CRS carries an authority code, else its name ("" when no CRS)."""
        nodes = _wkt_nodes(self.crs)
        if not nodes:
            return self.crs.strip()
        ids = re.findall(r'(?:AUTHORITY|ID)\[\s*"([^"]+)"\s*,\s*"?([^",\]]+)"?\s*\]\s*\]\s*$', self.crs)
        if ids:
            return f"{ids[-1][0]}:{ids[-1][1]}"
        return nodes[0][1]

    def resampled(self, out_to_this: np.ndarray) -> Georef:
        """The georeference of an image whose pixel ``p`` lies at this image's pixel ``out_to_this @ p``.

        Exact composition, pixel centres to corners and back: ``T @ S(+0.5) @ M @ S(-0.5)``.
        """
        m = self.matrix @ _HALF @ _affine(out_to_this, "georeference") @ _UNHALF
        return Georef(self.crs, (m[0, 0], m[0, 1], m[0, 2], m[1, 0], m[1, 1], m[1, 2]))

    def describe(self) -> str:
        """``"EPSG:32633, 10 m pixels"``, for messages."""
        unit = length_unit(self.units) or self.units or "map-unit"
        return f"{self.name or 'no CRS'}, {_size_text(self.pixel_size, unit)} pixels"


@dataclass(frozen=True)
class ImageMeta:
    """Metadata of an image file that the pixels alone do not carry.

    Parameters
    ----------
    pixel_size : (float, float) or None
        Physical ``(x, y)`` size of one pixel in :attr:`unit`; for a GeoTIFF in a projected CRS,
        the ground size from the geotransform.
    unit : str or None
        Unit of ``pixel_size`` as OME spells it (``"µm"``, ``"mm"``, ``"cm"``, ``"m"``, ``"in"``, a key of
        :data:`LENGTH_UNITS`), or the CRS's own unit name when it is not a length (``"degree"``).
    georef : Georef or None
    format : str
        What was read: ``"png"``, ``"jpeg"``, ``"tiff"``, ``"ome-tiff"``, ``"geotiff"``, ...
        (``""``: not read from a file).
    level, levels : int
        The pyramid level read (0 = full resolution) and how many the file has.
    series : int
        The series (image) of a multi-image TIFF that was read.
    unread : tuple of str
        Metadata the file holds that could not be interpreted, each a phrase naming it and the fix.
    """

    pixel_size: tuple[float, float] | None = None
    unit: str | None = None
    georef: Georef | None = None
    format: str = ""
    level: int = 0
    levels: int = 1
    series: int = 0
    unread: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.pixel_size is not None:
            size = tuple(float(v) for v in self.pixel_size)
            if len(size) != 2 or not all(math.isfinite(v) and v > 0 for v in size):
                raise MetadataError(
                    f"pixel_size must be two positive numbers (x, y), got {self.pixel_size!r}"
                )
            object.__setattr__(self, "pixel_size", size)
        if not 0 <= self.level < self.levels:
            raise MetadataError(f"level {self.level} is outside 0..{self.levels - 1}")
        object.__setattr__(self, "unread", tuple(self.unread))

    def pixel_size_in(self, unit: str) -> tuple[float, float] | None:
        """:attr:`pixel_size` converted to ``unit`` (a key of :data:`LENGTH_UNITS`); None when unknown."""
        have, want = length_unit(self.unit), length_unit(unit)
        if want is None:
            raise MetadataError(f"{unit!r} is not a length unit; use one of {', '.join(LENGTH_UNITS)}")
        if self.pixel_size is None or have is None:
            return None
        k = LENGTH_UNITS[have] / LENGTH_UNITS[want]
        return self.pixel_size[0] * k, self.pixel_size[1] * k

    def resampled(self, out_to_this: np.ndarray) -> ImageMeta:
        """Metadata of an image whose pixel ``p`` lies at this image's pixel ``out_to_this @ p``.

        Parameters
        ----------
        out_to_this : ndarray
            ``(3, 3)`` affine, pixel centres in OpenCV's convention on both sides.

        Returns
        -------
        ImageMeta
            Pixel size scaled by the lengths of the new pixel's edges, georeference composed exactly;
            the other fields (format, level, series, unread: where the data came from) kept.

        Raises
        ------
        MetadataError
            When ``out_to_this`` is projective and there is a pixel size or georeference to carry.
        """
        if self.pixel_size is None and self.georef is None:
            return self
        what = "georeference" if self.georef is not None else "pixel size"
        m = _affine(out_to_this, what)
        size = None
        if self.pixel_size is not None:
            px, py = self.pixel_size
            size = (math.hypot(px * m[0, 0], py * m[1, 0]), math.hypot(px * m[0, 1], py * m[1, 1]))
        georef = self.georef.resampled(m) if self.georef is not None else None
        return dataclasses.replace(self, pixel_size=size, georef=georef)

    def scaled(self, factor: float | tuple[float, float]) -> ImageMeta:
        """Metadata of this image resized by ``factor`` (``cv2.resize``'s convention; ``(sx, sy)`` or one)."""
        sx, sy = np.broadcast_to(np.asarray(factor, np.float64), (2,)).tolist()
        if not (sx > 0 and sy > 0):
            raise MetadataError(f"a scale factor must be positive, got {factor!r}")
        return self.resampled(scale_matrix(sx, sy))

    @property
    def has_grid(self) -> bool:
        """Whether it places the pixels in physical or map space (a pixel size or a georeference)."""
        return self.pixel_size is not None or self.georef is not None

    def grid_dict(self) -> dict[str, Any] | None:
        """The pixel size and georeference as JSON types (None when it has neither), for the
        documents that record which grid an image lay on (``transform.json``)."""
        if not self.has_grid:
            return None
        g = self.georef
        return {
            "pixel_size": None if self.pixel_size is None else list(self.pixel_size),
            "unit": self.unit,
            "crs": None if g is None else g.crs,
            "geotransform": None if g is None else list(g.transform),
        }

    @classmethod
    def from_grid_dict(cls, payload: Any) -> ImageMeta:
        """The metadata of a :meth:`grid_dict` payload (None: none).

        Raises
        ------
        MetadataError
            When the payload is not one.
        """
        if payload is None:
            return cls()
        if not isinstance(payload, Mapping):
            raise MetadataError(f"an image grid is a JSON object, got {type(payload).__name__}")
        try:
            size, geotransform = payload.get("pixel_size"), payload.get("geotransform")
            crs = str(payload.get("crs") or "")
            georef = None if geotransform is None else Georef(crs, tuple(geotransform))
            unit = payload.get("unit")
            return cls(
                pixel_size=None if size is None else (float(size[0]), float(size[1])),
                unit=None if unit is None else str(unit),
                georef=georef,
            )
        except (TypeError, ValueError, IndexError, KeyError) as exc:
            raise MetadataError(f"an image grid has malformed fields ({exc})") from None

    def describe_pixel_size(self) -> str:
        """``"0.5 µm pixels"`` (``"0.5 x 0.25 µm pixels"``, ``"2, no unit"``) for messages, or ``""``."""
        if self.pixel_size is None:
            return ""
        if self.unit is None:
            return f"{_size_text(self.pixel_size, '')}, no unit".replace(" ,", ",")
        return f"{_size_text(self.pixel_size, self.unit)} pixels"


@dataclass(frozen=True, eq=False)
class Raster:
    """An image and its metadata.

    Parameters
    ----------
    pixels : ndarray
        ``(H, W)`` or ``(H, W, C)``, any dtype; 3/4-channel colour in OpenCV's BGR(A) order as
        :func:`infra.io.read_image` gives it, other channel counts (fluorescence) in file order.
    meta : ImageMeta
    """

    pixels: np.ndarray
    meta: ImageMeta = dataclasses.field(default_factory=ImageMeta)

    def __post_init__(self) -> None:
        if self.pixels.ndim not in (2, 3):
            raise MetadataError(f"a raster is (H, W) or (H, W, C), got shape {self.pixels.shape}")
