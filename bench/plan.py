"""Which pairs to evaluate: :func:`plan` turns a :class:`BenchConfig` into :class:`PairTask` recipes.

No image is decoded here. Tasks carry recipes, not pixels: (source,
transformation) for synthetic pairs, file paths and the ground-truth
homography for real ones. Every bad input (unknown source, missing folder,
unreadable manifest, invalid entry, singular homography) becomes a
:class:`~bench.results.Skipped` with its reason; the rest of the plan goes on.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .config import BenchConfig
from .results import Skipped
from .transforms import BUNDLED, QUICK_BUNDLED, TRANSFORMS, Source, folder_sources

__all__ = ["ManifestEntry", "PairTask", "manifest_entries", "plan", "synthetic_sources"]

#: Keys every manifest entry needs.
MANIFEST_KEYS = ("name", "kind", "image1", "image2", "H_1to2")


@dataclass(frozen=True)
class PairTask:
    """One image pair, by recipe.

    Attributes
    ----------
    protocol : {"synthetic", "real"}
    index : int
        Position in the plan (orders the results).
    name : str
        ``"<source>/<transform>"`` or the manifest entry name.
    group : str
        Transformation label (synthetic) or manifest ``kind`` (real).
    source : Source or None
        Synthetic: the source image.
    transform : str or None
        Synthetic: key of :data:`bench.transforms.TRANSFORMS`.
    image1, image2 : Path or None
        Real: the two image files.
    homography : tuple of tuples or None
        Real: the ground-truth homography (row-major 3x3).
    """

    protocol: str
    index: int
    name: str
    group: str
    source: Source | None = None
    transform: str | None = None
    image1: Path | None = None
    image2: Path | None = None
    homography: tuple[tuple[float, ...], ...] | None = None


@dataclass(frozen=True)
class ManifestEntry:
    """One valid entry of a manifest of real pairs.

    Attributes
    ----------
    name, kind : str
    image1, image2 : Path
        Resolved against the manifest's folder; both exist and OpenCV can read them.
    homography : tuple of tuples
        ``H_1to2`` (image-1 to image-2 pixels), finite, invertible, scaled so that ``H[2][2] == 1``
        unless that entry is (near) zero.
    """

    name: str
    kind: str
    image1: Path
    image2: Path
    homography: tuple[tuple[float, ...], ...]


# --------------------------------------------------------------------------- synthetic sources


def _bundled_sources(config: BenchConfig) -> tuple[tuple[Source, ...], list[Skipped]]:
    import skimage.data

    names: tuple[str, ...] = QUICK_BUNDLED if config.quick else BUNDLED
    if config.sources is not None:
        names = config.sources
    sources: list[Source] = []
    skipped: list[Skipped] = []
    for name in names:
        if name.startswith("_") or not callable(getattr(skimage.data, name, None)):
            skipped.append(Skipped(f"source {name}", None, "skimage.data has no such image"))
        else:
            sources.append(Source(name))
    return tuple(sources), skipped


def _folder_sources(config: BenchConfig, folder: Path) -> tuple[tuple[Source, ...], list[Skipped]]:
    if not folder.is_dir():
        return (), [Skipped(f"images {folder}", None, "folder not found; synthetic protocol not run")]
    skipped: list[Skipped] = []
    found = folder_sources(folder)
    if config.sources is not None:
        by_name = {s.name: s for s in found}
        missing = [n for n in config.sources if n not in by_name]
        skipped += [Skipped(f"source {n}", None, f"no image named {n!r} in {folder}") for n in missing]
        found = tuple(by_name[n] for n in config.sources if n in by_name)
    readable = []
    for source in found:
        if source.path is not None and not cv2.haveImageReader(str(source.path)):
            skipped.append(Skipped(f"source {source.path}", None, "OpenCV cannot read this file as an image"))
        else:
            readable.append(source)
    if not readable:
        skipped.append(Skipped(f"images {folder}", None, "no readable image; synthetic protocol not run"))
    return tuple(readable[:2] if config.quick else readable), skipped


def synthetic_sources(config: BenchConfig) -> tuple[tuple[Source, ...], list[Skipped]]:
    """The source images of the synthetic protocol: bundled ``skimage.data`` names or ``config.images``.

    Returns
    -------
    sources : tuple of Source
    skipped : list of Skipped
        Unknown names, unreadable files, a missing folder.
    """
    if config.images is None:
        return _bundled_sources(config)
    return _folder_sources(config, config.images)


# --------------------------------------------------------------------------- real pairs


def _manifest_entry(raw: Any, position: int, root: Path) -> ManifestEntry | Skipped:
    """Validate one manifest entry: the entry, or why it is skipped."""
    name = raw.get("name") if isinstance(raw, dict) else None
    label = f"manifest entry {name!r}" if isinstance(name, str) else f"manifest entry #{position}"
    if not isinstance(raw, dict):
        return Skipped(label, None, f"expected an object, got {type(raw).__name__}")
    missing = [k for k in MANIFEST_KEYS if k not in raw]
    if missing:
        return Skipped(label, None, f"missing key(s) {', '.join(missing)}")
    for key in ("image1", "image2"):
        path = root / str(raw[key])
        if not path.is_file():
            return Skipped(label, None, f"{key} file not found: {path}")
        if not cv2.haveImageReader(str(path)):
            return Skipped(label, None, f"{key} is not an image OpenCV can read: {path}")
    try:
        hom = np.array(raw["H_1to2"], dtype=np.float64)
    except (TypeError, ValueError):
        return Skipped(label, None, "H_1to2 is not a numeric 3x3 matrix")
    if hom.shape != (3, 3) or not np.isfinite(hom).all():
        return Skipped(label, None, f"H_1to2 must be a finite 3x3 matrix, got shape {hom.shape}")
    if abs(hom[2, 2]) > 1e-12:
        hom = hom / hom[2, 2]
    if np.linalg.cond(hom) > 1e12:
        return Skipped(label, None, "H_1to2 is singular (not invertible); the pair cannot be evaluated")
    return ManifestEntry(
        name=str(raw["name"]),
        kind=str(raw["kind"]),
        image1=root / str(raw["image1"]),
        image2=root / str(raw["image2"]),
        homography=tuple(tuple(float(v) for v in row) for row in hom),
    )


def _read_manifest(manifest: Path) -> list[Any] | Skipped:
    if not manifest.is_file():
        return Skipped(f"manifest {manifest}", None, "file not found; real protocol not run")
    try:
        raw = json.loads(manifest.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return Skipped(f"manifest {manifest}", None, f"cannot be read as JSON ({exc}); real protocol not run")
    if not isinstance(raw, list):
        return Skipped(f"manifest {manifest}", None, "expected a JSON list of pairs; real protocol not run")
    return raw


def _valid_entries(raw: list[Any], root: Path) -> tuple[list[ManifestEntry], list[Skipped]]:
    entries: list[ManifestEntry] = []
    skipped: list[Skipped] = []
    seen: set[str] = set()
    for position, item in enumerate(raw):
        entry = _manifest_entry(item, position, root)
        if isinstance(entry, Skipped):
            skipped.append(entry)
        elif entry.name in seen:
            skipped.append(Skipped(f"manifest entry {entry.name!r}", None, "duplicate name; first one kept"))
        else:
            seen.add(entry.name)
            entries.append(entry)
    return entries, skipped


def manifest_entries(config: BenchConfig) -> tuple[list[ManifestEntry], list[Skipped]]:
    """The valid entries of ``config.manifest``, narrowed to ``config.pairs`` and, if ``quick``, one per kind.

    Returns
    -------
    entries : list of ManifestEntry
        In manifest order.
    skipped : list of Skipped
        The manifest itself (missing, not JSON, not a list) or each bad entry, with its reason.
    """
    if config.manifest is None:
        return [], []
    raw = _read_manifest(config.manifest)
    if isinstance(raw, Skipped):
        return [], [raw]
    entries, skipped = _valid_entries(raw, config.manifest.parent)
    if config.pairs is not None:
        wanted = set(config.pairs)
        known = {e.name for e in entries}
        skipped += [
            Skipped(f"pair {n}", None, "not a (valid) entry of the manifest")
            for n in config.pairs
            if n not in known
        ]
        entries = [e for e in entries if e.name in wanted]
    if config.quick:
        first: dict[str, ManifestEntry] = {}
        for e in entries:
            first.setdefault(e.kind, e)
        entries = list(first.values())
    return entries, skipped


# --------------------------------------------------------------------------- the plan


def plan(config: BenchConfig) -> tuple[tuple[PairTask, ...], tuple[Skipped, ...]]:
    """The pairs to evaluate and what was skipped while finding them (no image is decoded).

    Parameters
    ----------
    config : BenchConfig

    Returns
    -------
    tasks : tuple of PairTask
        Synthetic pairs first (source by source, every transformation), then real ones;
        ``index`` is the position in this tuple.
    skipped : tuple of Skipped
    """
    tasks: list[PairTask] = []
    skipped: list[Skipped] = []
    if "synthetic" in config.protocols:
        sources, skips = synthetic_sources(config)
        skipped += skips
        for source in sources:
            for key in config.transforms:
                name, group = f"{source.name}/{key}", TRANSFORMS[key].label
                tasks.append(PairTask("synthetic", len(tasks), name, group, source, key))
    if "real" in config.protocols:
        entries, skips = manifest_entries(config)
        skipped += skips
        for e in entries:
            tasks.append(
                PairTask(
                    "real",
                    len(tasks),
                    e.name,
                    e.kind,
                    image1=e.image1,
                    image2=e.image2,
                    homography=e.homography,
                )
            )
    return tuple(tasks), tuple(skipped)
