"""Transforms in other tools' files: ITK (SimpleITK, ANTs, 3D Slicer) and OpenCV, by suffix.

:data:`EXPORT_FORMATS` is the table, :func:`export_transform` writes one. The files are
written by hand (no SimpleITK in the package); ``tests/register/test_export.py`` reads them
with SimpleITK and ``cv2.FileStorage`` themselves. ``docs/register.md`` says how to load them.

ITK's convention differs from ours: an ITK transform maps points of the FIXED image's
physical space to the MOVING image's (the direction ``Resample`` needs), and physical
points are ``origin + spacing * index``, with index (0, 0) the centre of the first pixel,
as our pixel coordinates are.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from infra.output import write_atomic

from .errors import RegisterError
from .transform import Transform
from .warp import grid_step

__all__ = [
    "EXPORT_FORMATS",
    "FIELD_TOLERANCE",
    "ExportFormat",
    "ExportOptions",
    "export_transform",
    "field_path",
    "itk_affine_matrix",
    "opencv_maps",
    "write_itk",
    "write_opencv",
]

#: A homography's displacement field is refined until bilinear interpolation between its grid
#: points reproduces the mapping to this (moving pixels).
FIELD_TOLERANCE = 0.01
#: The finest grid (pixels) and the most points the refinement of a homography's field goes to.
_FINEST_STEP = 2
_FIELD_POINTS = 4_000_000


@dataclass(frozen=True)
class ExportOptions:
    """How a transform is written out.

    Attributes
    ----------
    fixed_spacing, moving_spacing : (float, float)
        Pixel size (x, y) of each image in physical units (ITK only; e.g. micrometres from
        OME ``PhysicalSizeX/Y``, metres of a GeoTIFF). Default 1: physical = pixel coordinates.
    fixed_origin, moving_origin : (float, float)
        Physical position of the centre of each image's first pixel (ITK only). Default 0.
    field_step : int or None
        Spacing (fixed pixels) of the displacement field of a homography or local model (ITK);
        None: a local model's is the grid :meth:`Transform.warp` uses (:func:`register.warp.grid_step`,
        8 px or more: ITK then resamples as our warp does); a homography's, from that step down,
        the coarsest whose bilinear interpolation reproduces it within :data:`FIELD_TOLERANCE`.
        A finer step follows a spline more closely (2 px: within about 0.01 px).
    map_step : int or None
        Spacing (fixed pixels) of the inverse maps of a local model (OpenCV); 1 writes full
        ``cv2.remap`` maps of the fixed image's size; None: :func:`register.warp.grid_step`.
    """

    fixed_spacing: tuple[float, float] = (1.0, 1.0)
    moving_spacing: tuple[float, float] = (1.0, 1.0)
    fixed_origin: tuple[float, float] = (0.0, 0.0)
    moving_origin: tuple[float, float] = (0.0, 0.0)
    field_step: int | None = None
    map_step: int | None = None

    def __post_init__(self) -> None:
        for name in ("fixed_spacing", "moving_spacing", "fixed_origin", "moving_origin"):
            value = getattr(self, name)
            try:
                pair = tuple(float(v) for v in value)
            except (TypeError, ValueError):
                pair = ()
            positive = "spacing" not in name or all(v > 0 for v in pair)
            if len(pair) != 2 or not all(math.isfinite(v) for v in pair) or not positive:
                what = "positive numbers" if "spacing" in name else "numbers"
                raise RegisterError(f"{name}={value!r}: give two finite {what} (x, y)")
            object.__setattr__(self, name, pair)
        for name in ("field_step", "map_step"):
            value = getattr(self, name)
            if value is not None and (not isinstance(value, int) or isinstance(value, bool) or value < 1):
                raise RegisterError(f"{name}={value!r}: give a whole number of pixels of at least 1")

    def physical(self, which: str) -> np.ndarray:
        """The 3x3 map from ``which`` (``fixed`` or ``moving``) pixels to physical points."""
        (sx, sy), (ox, oy) = getattr(self, f"{which}_spacing"), getattr(self, f"{which}_origin")
        return np.array([[sx, 0.0, ox], [0.0, sy, oy], [0.0, 0.0, 1.0]])


# ---------------------------------------------------------------------- ITK


def itk_affine_matrix(transform: Transform, options: ExportOptions) -> np.ndarray:
    """The 3x3 affine map of ITK's convention: fixed physical points -> moving physical points.

    Raises
    ------
    RegisterError
        When the transform is not affine (a homography or a local model: use a displacement field).
    """
    if not transform.is_affine:
        raise RegisterError("the transform is not affine; ITK takes it as a displacement field")
    back = (
        options.physical("moving")
        @ np.linalg.inv(transform.matrix)
        @ np.linalg.inv(options.physical("fixed"))
    )
    return back / back[2, 2]


def _numbers(values: np.ndarray) -> str:
    return " ".join(repr(float(v)) for v in np.asarray(values, np.float64).ravel())


def _itk_text(kind: str, parameters: np.ndarray, fixed: np.ndarray) -> str:
    return (
        "#Insight Transform File V1.0\n#Transform 0\n"
        f"Transform: {kind}\nParameters: {_numbers(parameters)}\nFixedParameters: {_numbers(fixed)}\n"
    )


def _grid(size: tuple[int, int], step: int) -> np.ndarray:
    """Fixed pixels ``(j * step, i * step)`` reaching one step past the image: (rows, cols, 2) float64."""
    h, w = size
    gy, gx = np.mgrid[0 : (h - 1) // step + 2, 0 : (w - 1) // step + 2].astype(np.float64) * step
    return np.stack([gx, gy], axis=2)


def _field_step(transform: Transform, options: ExportOptions) -> int:
    """The field's spacing: given; a local model's is the grid :meth:`Transform.warp` samples its inverse
    on (so that ITK resamples as our warp does); a homography's is refined from that step down until
    bilinear interpolation between its points reproduces it within :data:`FIELD_TOLERANCE` at the cells'
    centres (where it is worst), at most :data:`_FIELD_POINTS` points."""
    if options.field_step is not None:
        return options.field_step
    step = grid_step(transform.fixed_size)
    if transform.local is not None:
        return step
    while step > _FINEST_STEP:
        grid = _grid(transform.fixed_size, step)
        mid = (grid[:-1, :-1] + grid[1:, 1:]) / 2
        source = transform.inverse_points(grid.reshape(-1, 2)).reshape(grid.shape)
        bilinear = (source[:-1, :-1] + source[1:, 1:] + source[:-1, 1:] + source[1:, :-1]) / 4
        exact = transform.inverse_points(mid.reshape(-1, 2)).reshape(mid.shape)
        finer = max(_FINEST_STEP, step // 2)
        if (
            np.abs(bilinear - exact).max() <= FIELD_TOLERANCE
            or _grid_points(transform, finer) > _FIELD_POINTS
        ):
            break
        step = finer
    return step


def _grid_points(transform: Transform, step: int) -> int:
    h, w = transform.fixed_size
    return ((h - 1) // step + 2) * ((w - 1) // step + 2)


def _displacement_field(transform: Transform, options: ExportOptions) -> tuple[np.ndarray, int]:
    """ITK's displacement (fixed physical -> moving physical minus the point) on a grid of the fixed
    image: (rows, cols, 2) float64, and the grid's step in fixed pixels."""
    step = _field_step(transform, options)
    grid = _grid(transform.fixed_size, step)
    points = grid.reshape(-1, 2)
    source = transform.inverse_points(points)
    bad = ~np.isfinite(source).all(1)
    if bad.any():
        raise RegisterError(
            f"the local model cannot be inverted at {int(bad.sum())} of {len(points)} field points "
            "(it folds there); export it to OpenCV maps instead, or register again"
        )
    to_physical_f, to_physical_m = options.physical("fixed"), options.physical("moving")
    moving = source @ to_physical_m[:2, :2].T + to_physical_m[:2, 2]
    fixed = points @ to_physical_f[:2, :2].T + to_physical_f[:2, 2]
    return (moving - fixed).reshape(grid.shape), step


def _field_geometry(
    field: np.ndarray, step: int, options: ExportOptions
) -> tuple[list[int], list[float], list[float]]:
    """The field image's size (x, y), origin and spacing in physical units."""
    spacing = [step * s for s in options.fixed_spacing]
    return [field.shape[1], field.shape[0]], list(options.fixed_origin), spacing


def field_path(path: Path) -> Path:
    """Where the displacement field image of an ITK export at ``path`` goes: ``<stem>_field.mha``."""
    return path.with_name(f"{path.stem}_field.mha")


def _metaimage(field: np.ndarray, step: int, options: ExportOptions) -> bytes:
    """A MetaImage (``.mha``) of a 2-component float64 vector image, as ITK's image readers take it."""
    size, origin, spacing = _field_geometry(field, step, options)
    header = (
        "ObjectType = Image\nNDims = 2\nBinaryData = True\nBinaryDataByteOrderMSB = False\n"
        "CompressedData = False\nTransformMatrix = 1 0 0 1\n"
        f"Offset = {_numbers(np.array(origin))}\nCenterOfRotation = 0 0\nAnatomicalOrientation = ??\n"
        f"ElementSpacing = {_numbers(np.array(spacing))}\nDimSize = {size[0]} {size[1]}\n"
        "ElementNumberOfChannels = 2\nElementType = MET_DOUBLE\nElementDataFile = LOCAL\n"
    )
    return header.encode("ascii") + np.ascontiguousarray(field, "<f8").tobytes()


def write_itk(transform: Transform, path: Path, options: ExportOptions) -> list[Path]:
    """An ITK transform file; for a homography or a local model also its field as a MetaImage.

    An affine model is an ``AffineTransform_double_2_2`` (fixed physical -> moving physical,
    centre 0). ITK has no 2D projective transform, so a homography or a local model is a
    ``DisplacementFieldTransform_double_2_2`` on a grid over the fixed image, held in the
    transform file itself (``SimpleITK.ReadTransform`` reads it), and the same field is written
    beside it as ``<stem>_field.mha`` for tools that take displacement images (ANTs' ``-t``,
    Slicer, ``sitk.DisplacementFieldTransform(sitk.ReadImage(...))``).
    """
    if transform.is_affine:
        a = itk_affine_matrix(transform, options)
        write_atomic(
            path,
            _itk_text("AffineTransform_double_2_2", np.r_[a[:2, :2].ravel(), a[:2, 2]], np.zeros(2)).encode(),
        )
        return [path]
    field, step = _displacement_field(transform, options)
    size, origin, spacing = _field_geometry(field, step, options)
    fixed_parameters = np.r_[size, origin, spacing, [1.0, 0.0, 0.0, 1.0]]
    side = field_path(path)
    write_atomic(side, _metaimage(field, step, options))
    text = _itk_text("DisplacementFieldTransform_double_2_2", field, fixed_parameters)
    write_atomic(path, text.encode("ascii"))
    return [path, side]


# ---------------------------------------------------------------------- OpenCV


def opencv_maps(transform: Transform, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Moving (x, y) of the fixed pixels ``(j * step, i * step)``: map_x, map_y float32.

    With ``step`` 1 they are ``cv2.remap`` maps of the fixed image's size; else a grid reaching
    one step past the image, which ``register.warp.remap_maps`` (bilinear) expands.
    """
    if transform.local is None:
        grid = _grid(transform.fixed_size, step)
        source = transform.inverse_points(grid.reshape(-1, 2)).reshape(grid.shape).astype(np.float32)
    else:
        source = transform.source_grid(transform.fixed_size, step, None)
    if step == 1:
        source = source[: transform.fixed_size[0], : transform.fixed_size[1]]
    return np.ascontiguousarray(source[..., 0]), np.ascontiguousarray(source[..., 1])


def write_opencv(transform: Transform, path: Path, options: ExportOptions) -> list[Path]:
    """``cv2.FileStorage`` YAML or XML: ``matrix``, ``model``, ``direction``, the sizes, and for a
    local model its inverse maps (``map_step``, ``map_x``, ``map_y``)."""
    fs = cv2.FileStorage(f"transform{path.suffix.lower()}", cv2.FILE_STORAGE_WRITE | cv2.FILE_STORAGE_MEMORY)
    global_part = transform.matrix if not transform.inverted else np.linalg.inv(transform.matrix)
    fs.write("model", transform.model)
    fs.write("direction", "moving_to_fixed")
    fs.write("matrix", np.asarray(global_part / global_part[2, 2], np.float64))
    fs.write("fixed_size", np.array([transform.fixed_size], np.int32))
    fs.write("moving_size", np.array([transform.moving_size], np.int32))
    fs.write("local", "none" if transform.local is None else transform.local.kind)
    if transform.local is not None:
        step = options.map_step or grid_step(transform.fixed_size)
        map_x, map_y = opencv_maps(transform, step)
        fs.write("map_step", step)
        fs.write("map_x", map_x)
        fs.write("map_y", map_y)
    write_atomic(path, fs.releaseAndGetString().encode("utf-8"))
    return [path]


# ---------------------------------------------------------------------- the table


@dataclass(frozen=True)
class ExportFormat:
    """One entry of :data:`EXPORT_FORMATS`: a format, its readers, and its writer."""

    name: str
    description: str
    write: Callable[[Transform, Path, ExportOptions], list[Path]]


_ITK = ExportFormat(
    "itk",
    "ITK transform (SimpleITK, ANTs, 3D Slicer): AffineTransform fixed -> moving in physical space; "
    "a homography or local model as a displacement field (also beside it as <stem>_field.mha)",
    write_itk,
)
_OPENCV = ExportFormat(
    "opencv",
    "OpenCV FileStorage: the 3x3 matrix moving -> fixed (cv2.warpPerspective), and the inverse maps of a "
    "local model (cv2.remap)",
    write_opencv,
)
#: Export formats by suffix.
EXPORT_FORMATS: dict[str, ExportFormat] = {
    ".tfm": _ITK,
    ".txt": _ITK,
    ".yml": _OPENCV,
    ".yaml": _OPENCV,
    ".xml": _OPENCV,
}


def export_transform(
    transform: Transform, path: str | Path, options: ExportOptions | None = None
) -> list[Path]:
    """Write ``transform`` in the format of ``path``'s suffix (:data:`EXPORT_FORMATS`), atomically.

    Returns
    -------
    list of Path
        The files written (an ITK field also writes ``<stem>_field.mha`` beside the file).

    Raises
    ------
    RegisterError
        For a suffix not in the table (listing those that are), or a transform that cannot be
        written (a local model that folds where the field needs its inverse).
    """
    path = Path(path)
    entry = EXPORT_FORMATS.get(path.suffix.lower())
    if entry is None:
        raise RegisterError(
            f"{path}: suffix {path.suffix or '(none)'} is not an export format; "
            f"give one of {', '.join(EXPORT_FORMATS)}"
        )
    return entry.write(transform, path, options or ExportOptions())
