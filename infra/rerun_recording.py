"""Reading a ``.rrd`` recording back: what each entity holds and how often it was logged.

:func:`recording_contents` and :func:`recording_rows` are what the tests use to check
a recording against ``docs/rerun.md``; they import rerun (extra ``[rerun]``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["recording_contents", "recording_rows"]


#: The component whose length is the instance count of an archetype (others may be one splat value).
_PRIMARY = {
    "Points2D": "positions",
    "LineStrips2D": "strips",
    "Boxes2D": "half_sizes",
    "Image": "buffer",
    "EncodedImage": "blob",
    "TextDocument": "text",
    "Scalars": "scalars",
    "BarChart": "values",
}


def recording_contents(path: str | Path) -> dict[str, dict[str, int]]:
    """What a ``.rrd`` recording holds: instances per archetype per entity, at its last log.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    dict
        ``{entity path (no leading /): {archetype: instances}}``, e.g.
        ``{"detect/image1/keypoints/corner": {"Points2D": 998}}``. Instances are
        points, strips, boxes, images (1) or documents (1) of the entity's last
        row (0 for an empty batch). Rerun's own entities (``__properties``) are
        left out.
    """
    from rerun.chunk import RrdReader

    contents: dict[str, dict[str, int]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        entity = chunk.entity_path.strip("/")
        if entity.startswith("__") or chunk.num_rows == 0:
            continue
        batch = chunk.to_record_batch()
        found: dict[str, int] = {}
        for field, column in zip(batch.schema, batch.columns, strict=True):
            meta = field.metadata or {}
            if meta.get(b"rerun:kind") != b"data" or b"rerun:archetype" not in meta:
                continue
            archetype = meta[b"rerun:archetype"].decode().rpartition(".")[2]
            component = field.name.rpartition(":")[2]
            last = column[batch.num_rows - 1]
            count = len(last) if last.is_valid else 0
            if archetype in _PRIMARY:
                if component == _PRIMARY[archetype]:
                    found[archetype] = count
            else:  # the longest component
                found[archetype] = max(found.get(archetype, 0), count)
        contents.setdefault(entity, {}).update(found)
    return contents


def recording_rows(path: str | Path, timeline: str | None = None) -> dict[str, dict[str, int]]:
    """How many times each archetype was logged per entity of a ``.rrd`` recording.

    Parameters
    ----------
    path : str or Path
    timeline : str, optional
        Count only rows that have a time on this timeline (e.g. ``"pair"``).

    Returns
    -------
    dict
        ``{entity path (no leading /): {archetype: rows}}``, e.g.
        ``{"stitch/pairs/inliers": {"Scalars": 3}}`` for one scalar per pair
        (one row per :meth:`~ahfd.observe.Observer.scalar` call, one per step of
        :meth:`~ahfd.observe.Observer.series`). Rerun's own entities
        (``__properties``) are left out.
    """
    import pyarrow.compute as pc
    from rerun.chunk import RrdReader

    rows: dict[str, dict[str, int]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        entity = chunk.entity_path.strip("/")
        if entity.startswith("__") or chunk.num_rows == 0:
            continue
        batch = chunk.to_record_batch()
        if timeline is not None and timeline not in batch.schema.names:
            continue
        logged: dict[str, Any] = {}  # archetype -> rows where one of its components is present
        for field, column in zip(batch.schema, batch.columns, strict=True):
            meta = field.metadata or {}
            if meta.get(b"rerun:kind") != b"data" or b"rerun:archetype" not in meta:
                continue
            archetype = meta[b"rerun:archetype"].decode().rpartition(".")[2]
            present = column.is_valid()
            logged[archetype] = pc.or_(logged[archetype], present) if archetype in logged else present
        found = rows.setdefault(entity, {})
        for archetype, present in logged.items():
            if timeline is not None:
                present = pc.and_(present, batch.column(timeline).is_valid())
            found[archetype] = found.get(archetype, 0) + int(pc.sum(present).as_py() or 0)
    return {e: f for e, f in rows.items() if f}
