"""Point files: CSV ``x,y`` and GeoJSON (as QuPath exports annotations), read and written back.

A file is read into a :class:`CsvPoints` or :class:`GeoJsonPoints`: its (N, 2) ``xy`` (pixels,
OpenCV convention) and what it needs to be written again in the same layout with other
coordinates (:meth:`~CsvPoints.with_xy`, :meth:`~CsvPoints.write`): the other CSV columns, the
GeoJSON structure and properties. :data:`POINT_FORMATS` lists the formats by suffix.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from infra.output import write_atomic

from .errors import RegisterError

__all__ = [
    "GEOMETRY_DEPTH",
    "POINT_FORMATS",
    "CsvPoints",
    "GeoJsonPoints",
    "PointFile",
    "read_point_file",
    "read_points",
    "write_points",
]

#: GeoJSON geometry types by how deep their positions are nested in ``coordinates``
#: (0: one position, 1: a list of positions, 2: a list of such lists, ...).
GEOMETRY_DEPTH = {
    "Point": 0,
    "MultiPoint": 1,
    "LineString": 1,
    "MultiLineString": 2,
    "Polygon": 2,
    "MultiPolygon": 3,
}
#: Members of a Feature that hold a geometry: GeoJSON's, and QuPath's cell nuclei.
_FEATURE_GEOMETRIES = ("geometry", "nucleusGeometry")


class PointFile(Protocol):
    """Points read from a file, to be written back in the same layout."""

    @property
    def xy(self) -> np.ndarray:
        """(N, 2) float64: every point of the file, in file order."""
        ...

    def with_xy(self, xy: np.ndarray) -> PointFile:
        """The same file with these (N, 2) coordinates in place of ``xy``."""
        ...

    def write(self, path: str | Path) -> None:
        """Write it atomically; ``path``'s suffix must be one of its format's."""
        ...


#: How much of a CSV's first line an error shows (a one-line GeoJSON is the whole file).
_SHOWN = 80


def _text(path: Path, what: str) -> str:
    """The file's text (UTF-8, with or without a byte-order mark)."""
    if not path.is_file():
        raise RegisterError(f"{path}: points file not found; give a {what} file")
    try:
        return path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError:
        raise RegisterError(f"{path}: not UTF-8 text; save it as UTF-8 {what}") from None


def _finite(xy: np.ndarray, count: int) -> np.ndarray:
    xy = np.asarray(xy, np.float64).reshape(-1, 2)
    if len(xy) != count:
        raise RegisterError(f"{len(xy)} points given for a file of {count}; give one (x, y) per point")
    bad = np.flatnonzero(~np.isfinite(xy).all(1))
    if len(bad):
        shown = ", ".join(str(i + 1) for i in bad[:10])
        raise RegisterError(
            f"{len(bad)} points could not be mapped (number {shown}{', ...' if len(bad) > 10 else ''} "
            "in file order): they lie where the local model folds or outside its reach"
        )
    return xy


# ---------------------------------------------------------------------- CSV


@dataclass(frozen=True, eq=False)
class CsvPoints:
    """A CSV file with ``x`` and ``y`` columns (any case; more columns are kept as they are).

    Attributes
    ----------
    xy : (N, 2) float64
    fields : tuple of str
        The header.
    rows : tuple of tuple of str
        The data rows as read (the ``x`` and ``y`` cells replaced on writing).
    columns : (int, int)
        Indices of ``x`` and ``y`` in ``fields``.
    """

    xy: np.ndarray
    fields: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    columns: tuple[int, int]

    suffixes = (".csv",)

    @classmethod
    def read(cls, path: str | Path) -> CsvPoints:
        """Raises RegisterError (naming the file and line) for a file that is missing, not UTF-8,
        without ``x`` and ``y`` columns or rows, or with values that are not finite numbers."""
        path = Path(path)
        text = _text(path, "CSV")
        reader = csv.reader(io.StringIO(text, newline=""))
        fields = next(reader, [])
        cols = [c.strip().lower() for c in fields]
        if "x" not in cols or "y" not in cols:
            first = text.splitlines()[0] if text.strip() else ""
            shown = repr(first if len(first) <= _SHOWN else first[:_SHOWN] + "...") if first else "empty"
            raise RegisterError(f"{path}: first line {shown}; the first line must name the columns x and y")
        xi, yi = cols.index("x"), cols.index("y")
        rows, xy = [], []
        for row in reader:
            if not row:  # a blank line
                continue
            line = reader.line_num
            cells = (row[xi] if xi < len(row) else None, row[yi] if yi < len(row) else None)
            try:
                x, y = float(cells[0]), float(cells[1])  # type: ignore[arg-type]
            except (TypeError, ValueError):
                raise RegisterError(
                    f"{path}, line {line}: x={cells[0]!r}, y={cells[1]!r} are not numbers"
                ) from None
            if not (np.isfinite(x) and np.isfinite(y)):
                raise RegisterError(f"{path}, line {line}: non-finite value; remove or fix that row")
            rows.append(tuple(row))
            xy.append((x, y))
        if not xy:
            raise RegisterError(f"{path}: no points; give at least one x,y row (or leave the points out)")
        return cls(np.asarray(xy, np.float64).reshape(-1, 2), tuple(fields), tuple(rows), (xi, yi))

    def with_xy(self, xy: np.ndarray) -> CsvPoints:
        return CsvPoints(_finite(xy, len(self.xy)), self.fields, self.rows, self.columns)

    def text(self) -> str:
        """The CSV text: the header, then each row with its ``x`` and ``y`` (shortest exact decimals)."""
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(self.fields)
        width = max(self.columns) + 1
        for row, (x, y) in zip(self.rows, self.xy.tolist(), strict=True):
            cells = list(row) + [""] * max(0, width - len(row))
            cells[self.columns[0]], cells[self.columns[1]] = repr(x), repr(y)
            writer.writerow(cells)
        return out.getvalue()

    def write(self, path: str | Path) -> None:
        write_atomic(_check_suffix(Path(path), self.suffixes, "CSV"), self.text().encode("utf-8"))


def read_points(path: str | Path) -> np.ndarray:
    """Points from a CSV file with an ``x,y`` header (more columns are ignored): (N, 2) float64.

    Raises
    ------
    RegisterError
        When the file is missing, not UTF-8, has no ``x`` and ``y`` columns, or holds values that
        are not finite numbers.
    """
    return CsvPoints.read(path).xy


def write_points(path: str | Path, xy: np.ndarray) -> None:
    """(N, 2) points to a CSV file with an ``x,y`` header, atomically."""
    xy = _finite(xy, len(np.asarray(xy).reshape(-1, 2)))
    CsvPoints(xy, ("x", "y"), tuple(("", "") for _ in range(len(xy))), (0, 1)).write(path)


# ---------------------------------------------------------------------- GeoJSON


@dataclass(frozen=True, eq=False)
class GeoJsonPoints:
    """A GeoJSON document: a FeatureCollection, a list of Features, one Feature or one geometry.

    Every position of every geometry (Point, MultiPoint, LineString, MultiLineString, Polygon,
    MultiPolygon, GeometryCollection; a Feature's ``geometry`` and QuPath's ``nucleusGeometry``)
    is a point, in document order; everything else (properties, ids, classifications) is kept.
    A third coordinate (z) is kept as it is; a ``bbox`` is recomputed on writing.

    Attributes
    ----------
    xy : (N, 2) float64
    document : object
        The parsed JSON (not modified: :meth:`with_xy` works on a copy).
    """

    xy: np.ndarray
    document: Any

    suffixes = (".geojson", ".json")

    @classmethod
    def read(cls, path: str | Path) -> GeoJsonPoints:
        """Raises RegisterError (naming the file and the member) for a file that is missing, not
        UTF-8 JSON, not GeoJSON, with malformed coordinates or without any position."""
        path = Path(path)
        try:
            document = json.loads(_text(path, "GeoJSON"))
        except json.JSONDecodeError as exc:
            raise RegisterError(
                f"{path}: not JSON ({exc.msg}, line {exc.lineno} column {exc.colno}); "
                "give GeoJSON (as QuPath's Export objects as GeoJSON writes)"
            ) from None
        except RecursionError:  # thousands of nested brackets: Python's parser gives up
            raise RegisterError(
                f"{path}: nested too deeply to be read; give GeoJSON (as QuPath's Export objects as "
                "GeoJSON writes)"
            ) from None
        try:
            return cls.from_document(document)
        except RegisterError as exc:
            raise RegisterError(f"{path}: {exc}") from None
        except RecursionError:
            raise RegisterError(f"{path}: nested too deeply to be read; give GeoJSON") from None

    @classmethod
    def from_document(cls, document: Any) -> GeoJsonPoints:
        """The points of a parsed GeoJSON document (raises RegisterError naming the member)."""
        parts = _walk(
            document, "the document", lambda coords, depth, where: _collect(coords, depth, where, [])
        )
        if not parts or not sum(len(p) for p in parts):
            raise RegisterError("no positions in any geometry; give GeoJSON with at least one point or shape")
        return cls(np.concatenate([p[:, :2] for p in parts]).astype(np.float64), document)

    def with_xy(self, xy: np.ndarray) -> GeoJsonPoints:
        xy = _finite(xy, len(self.xy))
        document = json.loads(json.dumps(self.document))  # a deep copy of plain JSON
        start = [0]

        def replace(coords: Any, depth: int, where: str) -> Any:
            old: list[np.ndarray] = []
            _collect(coords, depth, where, old)
            new = []
            for part in old:
                part = part.copy()
                part[:, :2] = xy[start[0] : start[0] + len(part)]
                start[0] += len(part)
                new.append(part)
            return _rebuild(coords, depth, iter(new)), new

        _walk(document, "the document", replace, rewrite=True)
        return GeoJsonPoints(xy, document)

    def text(self) -> str:
        return json.dumps(self.document, allow_nan=False) + "\n"

    def write(self, path: str | Path) -> None:
        write_atomic(_check_suffix(Path(path), self.suffixes, "GeoJSON"), self.text().encode("utf-8"))


Visit = Callable[[Any, int, str], Any]


def _walk(node: Any, where: str, visit: Visit, rewrite: bool = False) -> list[np.ndarray]:
    """Call ``visit(coordinates, depth, where)`` on every geometry under ``node``, in document order.

    With ``rewrite``, ``visit`` returns (new coordinates, their arrays): the coordinates are
    replaced and each ``bbox`` recomputed. Returns the arrays of the positions under ``node``.
    """
    found: list[np.ndarray] = []
    if isinstance(node, list):
        for i, item in enumerate(node):
            found += _walk(item, f"{where}[{i}]", visit, rewrite)
        return found
    if not isinstance(node, Mapping):
        raise RegisterError(f"{where} is a JSON {type(node).__name__}, not a GeoJSON object")
    kind = node.get("type")
    if kind in GEOMETRY_DEPTH:
        if "coordinates" not in node:
            raise RegisterError(f"{where}: a {kind} without coordinates")
        result = visit(node["coordinates"], GEOMETRY_DEPTH[kind], f"{where}.coordinates")
        if rewrite:
            node["coordinates"], found = result  # type: ignore[index]
        else:
            found = result
    else:
        for child, child_where in _members(node, kind, where):
            found += _walk(child, child_where, visit, rewrite)
    if rewrite and "bbox" in node:
        node["bbox"] = _bbox(found, node["bbox"])  # type: ignore[index]
    return found


def _members(node: Mapping[str, Any], kind: Any, where: str) -> list[tuple[Any, str]]:
    """The GeoJSON objects inside a FeatureCollection, Feature or GeometryCollection."""
    if kind == "Feature":
        return [(node[m], f"{where}.{m}") for m in _FEATURE_GEOMETRIES if node.get(m) is not None]
    member = {"FeatureCollection": "features", "GeometryCollection": "geometries"}.get(kind)
    if member is None:
        known = ", ".join(["FeatureCollection", "Feature", "GeometryCollection", *GEOMETRY_DEPTH])
        raise RegisterError(f"{where}: type={kind!r} is not GeoJSON; it must be one of {known}")
    if not isinstance(node.get(member), list):
        raise RegisterError(f"{where}: a {kind} without a list of {member}")
    return [(node[member], f"{where}.{member}")]


def _collect(coords: Any, depth: int, where: str, out: list[np.ndarray]) -> list[np.ndarray]:
    """The position lists of ``coords`` (nested ``depth`` deep) as (n, k >= 2) arrays, appended to ``out``."""
    if depth <= 1:
        positions = [coords] if depth == 0 else coords
        try:
            array = np.asarray(positions, np.float64)
        except (TypeError, ValueError):
            raise RegisterError(f"{where}: positions must be lists of 2 or 3 numbers") from None
        if array.size == 0 and depth == 1:
            array = array.reshape(0, 2)
        if array.ndim != 2 or array.shape[1] < 2 or not np.isfinite(array).all():
            raise RegisterError(f"{where}: positions must be lists of 2 or 3 finite numbers")
        out.append(array)
        return out
    if not isinstance(coords, list):
        raise RegisterError(f"{where}: coordinates nested {depth} lists deep expected")
    for i, item in enumerate(coords):
        _collect(item, depth - 1, f"{where}[{i}]", out)
    return out


def _rebuild(coords: Any, depth: int, new: Iterator[np.ndarray]) -> Any:
    if depth <= 1:
        values = next(new).tolist()
        return values[0] if depth == 0 else values
    return [_rebuild(item, depth - 1, new) for item in coords]


def _bbox(arrays: list[np.ndarray], old: Any) -> Any:
    """The bounds of the positions, in the layout of ``old`` ([x0, y0, x1, y1] or with z)."""
    xy = np.concatenate([a[:, :2] for a in arrays]) if arrays else np.zeros((0, 2))
    if not len(xy) or not isinstance(old, list) or len(old) not in (4, 6):
        return old
    lo, hi = xy.min(0).tolist(), xy.max(0).tolist()
    return [*lo, *hi] if len(old) == 4 else [*lo, old[2], *hi, old[5]]


# ---------------------------------------------------------------------- the table


def _check_suffix(path: Path, suffixes: tuple[str, ...], what: str) -> Path:
    if path.suffix.lower() not in suffixes:
        raise RegisterError(
            f"{path}: the points are {what}; give the output one of the suffixes {', '.join(suffixes)}"
        )
    return path


#: Point-file readers by suffix.
POINT_FORMATS: dict[str, Callable[[str | Path], PointFile]] = {
    ".csv": CsvPoints.read,
    ".geojson": GeoJsonPoints.read,
    ".json": GeoJsonPoints.read,
}


def read_point_file(path: str | Path) -> PointFile:
    """The points of a file, by its suffix (:data:`POINT_FORMATS`).

    Raises
    ------
    RegisterError
        For another suffix (listing those known), and as the format's reader does.
    """
    path = Path(path)
    reader = POINT_FORMATS.get(path.suffix.lower())
    if reader is None:
        raise RegisterError(
            f"{path}: suffix {path.suffix or '(none)'} is not a point file; "
            f"give one of {', '.join(POINT_FORMATS)}"
        )
    return reader(path)
