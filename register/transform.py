"""One type for every transform a registration finds: load and save, map points, invert, warp, rescale.

A :class:`Transform` maps the moving image's pixels to the fixed image's:
``x_f = local(matrix @ x_m)``, with ``matrix`` a 3x3 global model and ``local`` an optional
local model on top of it (:class:`register.warp.LocalWarp`). Pixel coordinates follow
OpenCV: (0, 0) is the centre of the top-left pixel. ``transform.json`` is its file
(:meth:`Transform.to_dict`, :meth:`Transform.load`; schema in ``docs/register.md``).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from infra.errors import MetadataError
from infra.meta import ImageMeta
from infra.output import SCHEMA_VERSION, stamp, write_json

from .errors import RegisterError
from .geometry import transform_points
from .local import local_from_dict
from .models import MODELS
from .warp import LocalWarp, grid_step, remap_maps, solve_field

__all__ = [
    "DIRECTIONS",
    "IMAGE_DTYPES",
    "REMAP_TILE",
    "TRANSFORM_FIELDS",
    "Transform",
    "remap_tiles",
    "resize_matrix_xy",
]

#: ``direction`` of ``transform.json``: whether the file's ``matrix`` and ``local`` (which map
#: its ``moving`` frame to its ``fixed`` frame) are applied as they are or inverted.
DIRECTIONS = ("moving_to_fixed", "fixed_to_moving")
#: The fields every transform file has.
TRANSFORM_FIELDS = ("model", "matrix", "fixed_size", "moving_size")
#: Fields of a registration report (``report.json``) that a transform file never has.
_REPORT_FIELDS = ("reasons", "timings_s")
#: Image dtypes :meth:`Transform.warp` keeps (float64 is resampled in float32, as OpenCV's maps are).
IMAGE_DTYPES = (np.uint8, np.uint16, np.int16, np.float32, np.float64)
#: Side of the tiles of the warped image remapped at once through a local model.
REMAP_TILE = 2048
#: Channels resampled by one OpenCV call (its documented limit).
_CHANNELS = 4
#: The model of a failed registration (the identity).
_NO_MODEL = "none"
#: What to do about a file that is not a transform.
_FIX = "give the transform.json of ahfd register --transform"

Factor = float | tuple[float, float]


def resize_matrix_xy(factor: Factor) -> np.ndarray:
    """The 3x3 map from an image's pixels to those of the image resized by ``factor`` (or (fx, fy)).

    ``cv2.resize`` resizes pixel centres: ``x' = (x + 0.5) s - 0.5`` on each axis.
    """
    sx, sy = _factor_pair(factor)
    return np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])


def _factor_pair(factor: Factor) -> tuple[float, float]:
    pair: tuple[Any, ...] = (factor, factor) if isinstance(factor, (int, float, np.number)) else tuple(factor)
    if len(pair) != 2 or not all(isinstance(v, (int, float, np.number)) for v in pair):
        raise RegisterError(f"rescale factor={factor!r}: give a number or a pair (x, y) of numbers")
    sx, sy = float(pair[0]), float(pair[1])
    if not (math.isfinite(sx) and math.isfinite(sy) and sx > 0 and sy > 0):
        raise RegisterError(f"rescale factor={factor!r}: the factors must be finite and positive")
    return sx, sy


@dataclass(frozen=True, eq=False)
class Transform:
    """A moving -> fixed mapping, global or local: ``x_f = local(matrix @ x_m)``.

    Attributes
    ----------
    matrix : (3, 3) float64
        The global model, moving -> fixed pixels (OpenCV convention). When ``inverted``, the
        global part of the mapping this transform undoes (fixed -> moving: see ``inverted``).
    model : str
        Motion model of ``matrix`` (a key of :data:`register.models.MODELS`, or ``none``).
    fixed_size, moving_size : (int, int)
        (height, width) of the frame this transform maps to (fixed) and from (moving).
    local : LocalWarp or None
        The local model on top of ``matrix`` (its own ``matrix`` is ``matrix``); None: global.
    inverted : bool
        Only with a local model (a global inverse is a matrix again): the transform is the
        inverse of ``x -> local(matrix @ x)``, which maps this transform's fixed frame to its
        moving frame; it is applied numerically (:meth:`map_points`) or directly (:meth:`warp`).
    inliers : int or None
        Correspondences that supported it (from the registration; None when not known).
    status : str or None
        The registration's status (``ok``, ``low_confidence``, ``failed``; None when not known).
    fixed_meta, moving_meta : ImageMeta
        The grids of the two frames beyond pixels, when the images had them (pixel size,
        georeference: ``transform.json``'s ``fixed_grid`` and ``moving_grid``); they follow
        :meth:`inverse` and :meth:`rescaled`.
    """

    matrix: np.ndarray
    model: str
    fixed_size: tuple[int, int]
    moving_size: tuple[int, int]
    local: LocalWarp | None = None
    inverted: bool = False
    inliers: int | None = None
    status: str | None = None
    fixed_meta: ImageMeta = field(default_factory=ImageMeta)
    moving_meta: ImageMeta = field(default_factory=ImageMeta)

    def __post_init__(self) -> None:
        matrix = _check_matrix(self.matrix, "matrix").copy()
        if self.local is not None and not np.allclose(self.local.matrix, matrix, rtol=1e-12, atol=1e-9):
            raise RegisterError(
                "the local model's matrix differs from the transform's; build both from one matrix"
            )
        if self.inverted and self.local is None:  # a global inverse is exact: keep it a plain matrix
            matrix = np.linalg.inv(matrix)
            matrix /= matrix[2, 2]
            object.__setattr__(self, "inverted", False)
        object.__setattr__(self, "matrix", matrix)
        object.__setattr__(self, "fixed_size", _size(self.fixed_size, "fixed_size"))
        object.__setattr__(self, "moving_size", _size(self.moving_size, "moving_size"))

    # ------------------------------------------------------------------ points

    @property
    def is_affine(self) -> bool:
        """Whether the whole mapping is one affine matrix (no local model, no perspective row)."""
        return self.local is None and bool(
            np.allclose(self.matrix[2], [0.0, 0.0, self.matrix[2, 2]], atol=1e-12)
        )

    def map_points(self, xy: np.ndarray) -> np.ndarray:
        """Moving-frame points (N, 2) in the fixed frame: (N, 2) float64.

        Exact for a global model; through an inverted local model, numeric to 1e-5 px
        (:func:`register.warp.solve_field`; NaN where it does not converge).
        """
        if self.local is None:
            return transform_points(self.matrix, xy)
        return self._solve(xy) if self.inverted else self.local.map_points(xy)

    def inverse_points(self, xy: np.ndarray) -> np.ndarray:
        """Fixed-frame points (N, 2) in the moving frame: (N, 2) float64 (the inverse of :meth:`map_points`).

        Exact for a global model; through a local model, numeric to 1e-5 px (fixed-point
        steps, then Newton's method: :func:`register.warp.solve_field`; NaN where the field
        folds and it does not converge).
        """
        if self.local is None:
            return transform_points(np.linalg.inv(self.matrix), xy)
        return self.local.map_points(xy) if self.inverted else self._solve(xy)

    def _solve(self, xy: np.ndarray) -> np.ndarray:
        """Points ``x`` through the inverse of ``x_m -> local(matrix @ x_m)``."""
        assert self.local is not None
        q = solve_field(self.local.displacement, xy)
        out = np.full_like(q, np.nan)
        ok = np.isfinite(q).all(1)
        out[ok] = transform_points(np.linalg.inv(self.matrix), q[ok])
        return out

    def inverse(self) -> Transform:
        """The fixed -> moving transform: an inverted matrix for a global model (exact), the local
        model marked ``inverted`` otherwise; the sizes swap."""
        swapped = dataclasses.replace(
            self,
            fixed_size=self.moving_size,
            moving_size=self.fixed_size,
            fixed_meta=self.moving_meta,
            moving_meta=self.fixed_meta,
        )
        if self.local is None:
            inv = np.linalg.inv(self.matrix)
            return dataclasses.replace(swapped, matrix=inv / inv[2, 2])
        return dataclasses.replace(swapped, inverted=not self.inverted)

    # ------------------------------------------------------------------ images

    def warp(
        self,
        image: np.ndarray,
        out_size: tuple[int, int] | None = None,
        out_to_fixed: np.ndarray | None = None,
    ) -> np.ndarray:
        """The moving image resampled in the fixed frame (bilinear, zero outside).

        Parameters
        ----------
        image : (H, W) or (H, W, C) ndarray
            The moving image: uint8, uint16, int16, float32 or float64, any number of channels.
        out_size : (int, int), optional
            (height, width) of the output; default ``fixed_size``.
        out_to_fixed : (3, 3), optional
            Output pixel ``p`` shows the fixed-frame point ``out_to_fixed @ p`` (default: the identity,
            the output is the fixed image's grid).

        Returns
        -------
        ndarray
            ``out_size`` by the image's channels, its dtype; zero where the moving image does not reach.
        """
        image = _check_image(image)
        h, w = _size(out_size or self.fixed_size, "out_size")
        to_fixed = None if out_to_fixed is None else _check_matrix(out_to_fixed, "out_to_fixed")
        src = image.astype(np.float32) if image.dtype == np.float64 else image
        if self.local is None:
            matrix = self.matrix if to_fixed is None else np.linalg.inv(to_fixed) @ self.matrix
            out = _by_channels(
                src,
                lambda part: cv2.warpPerspective(part, matrix, (w, h), flags=cv2.INTER_LINEAR, borderValue=0),
            )
        else:
            step = grid_step((h, w))
            out = remap_tiles(src, self.source_grid((h, w), step, to_fixed), step, (h, w))
        if image.ndim == 3 and out.ndim == 2:
            out = out[:, :, None]
        return out.astype(image.dtype, copy=False)

    def source_grid(self, size: tuple[int, int], step: int, to_fixed: np.ndarray | None = None) -> np.ndarray:
        """Moving (x, y) per point of the grid every ``step`` output pixels (``LocalWarp.inverse_grid``)."""
        assert self.local is not None
        if not self.inverted:
            return self.local.inverse_grid(size, step, to_fixed)
        h, w = size  # the stored mapping goes our fixed -> our moving: no inversion needed
        gy, gx = np.mgrid[0 : (h - 1) // step + 2, 0 : (w - 1) // step + 2].astype(np.float64) * step
        p = np.stack([gx.ravel(), gy.ravel()], 1)
        x = p if to_fixed is None else transform_points(to_fixed, p)
        return self.local.map_points(x).reshape(*gx.shape, 2).astype(np.float32)

    # ------------------------------------------------------------------ resolution

    def rescaled(self, moving_factor: Factor, fixed_factor: Factor) -> Transform:
        """The same mapping between the images resized by these factors (``cv2.resize``'s ``fx``, ``fy``).

        ``x' = (x + 0.5) s - 0.5`` on each axis (:func:`resize_matrix_xy`); a factor is a number
        or (x, y). Exact for the global models and the thin-plate spline (whose field rescales
        exactly). The sizes are rounded; :meth:`rescaled_to` takes them instead.
        """
        fm, ff = _factor_pair(moving_factor), _factor_pair(fixed_factor)
        moving = (round(self.moving_size[0] * fm[1]), round(self.moving_size[1] * fm[0]))
        fixed = (round(self.fixed_size[0] * ff[1]), round(self.fixed_size[1] * ff[0]))
        return self._resized(resize_matrix_xy(fm), resize_matrix_xy(ff), moving, fixed)

    def rescaled_to(self, moving_size: tuple[int, int], fixed_size: tuple[int, int]) -> Transform:
        """The same mapping between the images resized to these (height, width) (see :meth:`rescaled`)."""
        mh, mw = _size(moving_size, "moving_size")
        fh, fw = _size(fixed_size, "fixed_size")
        fm = (mw / self.moving_size[1], mh / self.moving_size[0])
        ff = (fw / self.fixed_size[1], fh / self.fixed_size[0])
        return self._resized(resize_matrix_xy(fm), resize_matrix_xy(ff), (mh, mw), (fh, fw))

    def _resized(
        self, moving: np.ndarray, fixed: np.ndarray, moving_size: tuple[int, int], fixed_size: tuple[int, int]
    ) -> Transform:
        framed = dataclasses.replace(
            self,
            moving_size=moving_size,
            fixed_size=fixed_size,
            moving_meta=self.moving_meta.resampled(np.linalg.inv(moving)),
            fixed_meta=self.fixed_meta.resampled(np.linalg.inv(fixed)),
        )
        if self.local is None:
            return dataclasses.replace(framed, matrix=fixed @ self.matrix @ np.linalg.inv(moving))
        # the stored local model maps our fixed frame to our moving frame when inverted
        local = self.local.rescaled(fixed, moving) if self.inverted else self.local.rescaled(moving, fixed)
        return dataclasses.replace(framed, matrix=local.matrix, local=local)

    # ------------------------------------------------------------------ files

    def to_dict(self) -> dict[str, Any]:
        """The ``transform.json`` payload, stamped with ``ahfd_version`` and ``schema_version``.

        The file's ``matrix`` and ``local`` always map its ``moving`` frame to its ``fixed``
        frame; ``direction`` says whether the transform applies them (``moving_to_fixed``) or
        their inverse (``fixed_to_moving``: an inverted local model, whose sizes are then written
        the file's way round).
        """
        fixed, moving = (
            (self.moving_size, self.fixed_size) if self.inverted else (self.fixed_size, self.moving_size)
        )
        grids = (self.moving_meta, self.fixed_meta) if self.inverted else (self.fixed_meta, self.moving_meta)
        return stamp(
            {
                "model": self.model,
                "matrix": self.matrix.tolist(),
                "direction": DIRECTIONS[int(self.inverted)],
                "fixed_size": list(fixed),
                "moving_size": list(moving),
                "inliers": self.inliers,
                "status": self.status,
                "local": None if self.local is None else self.local.to_dict(),
                "fixed_grid": grids[0].grid_dict(),
                "moving_grid": grids[1].grid_dict(),
            }
        )

    def save(self, path: str | Path) -> None:
        """Write :meth:`to_dict` to ``path`` atomically (``infra.output.write_json``)."""
        write_json(Path(path), self.to_dict())

    @classmethod
    def load(cls, path: str | Path) -> Transform:
        """The transform of a ``transform.json`` file (:meth:`to_dict`; today's and earlier files).

        Raises
        ------
        RegisterError
            Naming the file, when it is missing, not UTF-8 JSON, or not a valid transform.
        """
        path = Path(path)
        if not path.is_file():
            raise RegisterError(f"{path}: transform file not found; {_FIX}")
        try:
            payload = json.loads(path.read_bytes().decode("utf-8-sig"))
        except UnicodeDecodeError:
            raise RegisterError(f"{path}: not UTF-8 text; {_FIX}") from None
        except json.JSONDecodeError as exc:
            raise RegisterError(
                f"{path}: not JSON ({exc.msg}, line {exc.lineno} column {exc.colno}); {_FIX}"
            ) from None
        return cls.from_dict(payload, source=str(path))

    @classmethod
    def from_dict(cls, payload: Any, source: str = "transform") -> Transform:
        """The transform of a :meth:`to_dict` payload; ``source`` names it in errors (the file).

        Raises
        ------
        RegisterError
            When it is not a transform (a registration report, a field missing or malformed), its
            schema is newer than this version reads, or its local model's ``kind`` is unknown.
        """
        if not isinstance(payload, Mapping):
            raise RegisterError(
                f"{source}: not a transform (a JSON {type(payload).__name__}, not an object); {_FIX}"
            )
        _check_schema(payload, source)
        if any(k in payload for k in _REPORT_FIELDS):
            raise RegisterError(f"{source}: a registration report, not a transform file; {_FIX}")
        missing = [k for k in TRANSFORM_FIELDS if k not in payload]
        if missing:
            raise RegisterError(f"{source}: not a transform (no {', '.join(missing)}); {_FIX}")
        model, direction = payload["model"], payload.get("direction", DIRECTIONS[0])
        known = (*MODELS, _NO_MODEL)
        if model not in known:
            raise RegisterError(f"{source}: model={model!r} is unknown; it must be one of {', '.join(known)}")
        if direction not in DIRECTIONS:
            raise RegisterError(
                f"{source}: direction={direction!r}; it must be one of {', '.join(DIRECTIONS)}"
            )
        try:
            matrix = _check_matrix(payload["matrix"], "matrix")
            fixed, moving = (
                _size(payload["fixed_size"], "fixed_size"),
                _size(payload["moving_size"], "moving_size"),
            )
            local = _local(payload.get("local"), matrix)
            inliers = None if payload.get("inliers") is None else int(payload["inliers"])
            grids = [ImageMeta.from_grid_dict(payload.get(k)) for k in ("fixed_grid", "moving_grid")]
        except (RegisterError, MetadataError) as exc:
            raise RegisterError(f"{source}: {exc}") from None
        status = payload.get("status")
        if status is not None and not isinstance(status, str):
            raise RegisterError(f"{source}: status={status!r}; it must be a string or null")
        inverted = direction == DIRECTIONS[1]
        if inverted:  # the file's frames are the other way round from the transform's
            fixed, moving = moving, fixed
            grids.reverse()
        return cls(matrix, model, fixed, moving, local, inverted, inliers, status, grids[0], grids[1])


# ---------------------------------------------------------------------- checks


def _check_schema(payload: Mapping[str, Any], source: str) -> None:
    version = payload.get("schema_version", SCHEMA_VERSION)
    if not isinstance(version, int) or isinstance(version, bool):
        raise RegisterError(f"{source}: schema_version={version!r} is not a whole number; {_FIX}")
    if version > SCHEMA_VERSION:
        raise RegisterError(
            f"{source}: schema_version {version} is newer than this version reads ({SCHEMA_VERSION}); "
            "upgrade ahfd to read it"
        )


def _local(payload: Any, matrix: np.ndarray) -> LocalWarp | None:
    if payload is None:
        return None
    if not isinstance(payload, Mapping):
        raise RegisterError(f"local is a {type(payload).__name__}; it must be null or an object with a kind")
    try:
        return local_from_dict(payload, matrix)
    except RegisterError:  # an unknown kind: the message lists the known ones
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise RegisterError(
            f"local model {payload.get('kind')} is malformed ({type(exc).__name__}: {exc}); "
            "write it again with ahfd register --transform"
        ) from None


def _check_matrix(value: Any, name: str) -> np.ndarray:
    try:
        matrix = np.asarray(value, np.float64)
    except (TypeError, ValueError):
        raise RegisterError(f"{name} is not a 3x3 matrix of numbers") from None
    if matrix.shape != (3, 3):
        raise RegisterError(f"{name} of shape {matrix.shape}: it must be a 3x3 matrix of finite numbers")
    if not np.isfinite(matrix).all():
        bad = ", ".join(f"[{i}][{j}] = {matrix[i, j]}" for i, j in np.argwhere(~np.isfinite(matrix)))
        raise RegisterError(f"{name} contains a non-finite value ({bad}); it must hold finite numbers only")
    if abs(np.linalg.det(matrix)) < 1e-12:
        raise RegisterError(f"{name} is singular; it must be invertible")
    return matrix


def _size(value: Any, name: str) -> tuple[int, int]:
    try:
        h, w = (int(v) for v in value)
        exact = all(float(v) == int(v) for v in value)
    except (TypeError, ValueError):
        raise RegisterError(f"{name}={value!r}: give [height, width], two whole numbers") from None
    if not exact or h < 1 or w < 1:
        raise RegisterError(f"{name}={value!r}: give [height, width], two whole numbers of at least 1")
    return h, w


def _check_image(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if (
        image.ndim not in (2, 3)
        or image.shape[0] < 1
        or image.shape[1] < 1
        or (image.ndim == 3 and not image.shape[2])
    ):
        raise RegisterError(f"image of shape {image.shape}: give (H, W) or (H, W, C)")
    if image.dtype not in IMAGE_DTYPES:
        names = ", ".join(np.dtype(d).name for d in IMAGE_DTYPES)
        raise RegisterError(f"image of dtype {image.dtype}: convert it to one of {names}")
    return image


# ---------------------------------------------------------------------- resampling


def _by_channels(src: np.ndarray, resample: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """``resample`` on at most :data:`_CHANNELS` channels at a time (OpenCV's limit), stacked back."""
    if src.ndim == 2 or src.shape[2] <= _CHANNELS:
        return resample(src)
    parts = [
        resample(np.ascontiguousarray(src[:, :, c : c + _CHANNELS]))
        for c in range(0, src.shape[2], _CHANNELS)
    ]
    return np.concatenate([p if p.ndim == 3 else p[:, :, None] for p in parts], axis=2)


def _remapper(map_x: np.ndarray, map_y: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    def resample(part: np.ndarray) -> np.ndarray:
        return cv2.remap(part, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)

    return resample


def remap_tiles(src: np.ndarray, grid: np.ndarray, step: int, size: tuple[int, int]) -> np.ndarray:
    """``src`` resampled where ``grid`` (moving (x, y) every ``step`` output pixels) says, tile by tile.

    Tiles bound the maps' memory, and each tile reads only the part of ``src`` its maps reach
    (``cv2.remap`` takes images under 32767 px a side).

    Returns
    -------
    (h, w) or (h, w, C), ``src``'s dtype
    """
    h, w = size
    out = np.zeros((h, w, *src.shape[2:]), src.dtype)
    for y0 in range(0, h, REMAP_TILE):
        for x0 in range(0, w, REMAP_TILE):
            rows, cols = (y0, min(h, y0 + REMAP_TILE)), (x0, min(w, x0 + REMAP_TILE))
            map_x, map_y = remap_maps(grid, step, rows, cols)
            inside = (map_x > -1) & (map_x < src.shape[1]) & (map_y > -1) & (map_y < src.shape[0])
            if not inside.any():
                continue
            left = max(0, int(np.floor(map_x[inside].min())) - 1)
            top = max(0, int(np.floor(map_y[inside].min())) - 1)
            right = min(src.shape[1], int(np.ceil(map_x[inside].max())) + 2)
            bottom = min(src.shape[0], int(np.ceil(map_y[inside].max())) + 2)
            part = np.ascontiguousarray(src[top:bottom, left:right])
            tile = _by_channels(part, _remapper(map_x - left, map_y - top))
            out[rows[0] : rows[1], cols[0] : cols[1]] = tile.reshape(
                out[rows[0] : rows[1], cols[0] : cols[1]].shape
            )
    return out
