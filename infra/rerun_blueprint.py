"""The default viewer layout of a recording, described with :data:`rrb`.

:func:`default_blueprint` lays out matched pairs over each image's detection
(:func:`detection_view`); the commands' own layouts reuse :func:`detection_view`.
The descriptions are plain data (no rerun import): the logging process builds them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from .rerun_worker import rrb

__all__ = ["default_blueprint", "detection_view"]


def default_blueprint(images: Sequence[str] = ("image1", "image2"), pairs: Sequence[str] = ("pair",)) -> Any:
    """The default viewer layout: matched pairs on top, each image's detection below.

    Each image ``detect/<image>`` gets tabs *keypoints* (both branches over the
    preprocessed image), *entropy* (heat image and selected blocks over the
    preprocessed image) and *input*; each pair ``match/<pair>`` one view of the
    side-by-side images with the match lines and the warped outline. A side
    column holds the adaptive choices and matching summaries as text (tabs) and a
    plot of the scalars. About 35 blueprint entities for a pair: 5 ms to encode,
    once per recording.

    Parameters
    ----------
    images : sequence of str
        Names under ``detect/``.
    pairs : sequence of str
        Names under ``match/``.

    Returns
    -------
    dict
        A layout description (:data:`rrb`), built into a ``rerun.blueprint.Blueprint`` where
        rerun is imported.
    """
    detection = detection_view
    texts = [
        *(rrb.TextDocumentView(name=f"{p}: matching", origin=f"match/{p}/summary") for p in pairs),
        *(rrb.TextDocumentView(name=f"{n}: adaptive", origin=f"detect/{n}/adaptive") for n in images),
    ]
    plot = rrb.TimeSeriesView(
        name="scalars",
        origin="/",
        contents=[
            *(f"detect/{n}/adaptive/**" for n in images),
            *(f"match/{p}/summary/**" for p in pairs),
        ],
        interaction=rrb.PlotInteraction(points_display="Always"),
    )
    side = rrb.Vertical(rrb.Tabs(*texts, name="text"), plot, row_shares=[2, 1])
    rows = []
    if pairs:
        rows.append(rrb.Horizontal(*(rrb.Spatial2DView(name=p, origin=f"match/{p}") for p in pairs)))
    if images:
        rows.append(rrb.Horizontal(*(detection(n) for n in images)))
    if not rows:
        return rrb.Blueprint(auto_views=True)
    main = rrb.Vertical(*rows, row_shares=[1] * len(rows)) if len(rows) > 1 else rows[0]
    return rrb.Blueprint(rrb.Horizontal(main, side, column_shares=[3, 1]), collapse_panels=False)


def detection_view(name: str) -> Any:
    """The tabs of one image's detection, ``detect/<name>``: keypoints, entropy and input.

    Parameters
    ----------
    name : str

    Returns
    -------
    dict
        A layout description of ``rerun.blueprint.Tabs`` (:data:`rrb`).
    """
    origin = f"detect/{name}"
    return rrb.Tabs(
        rrb.Spatial2DView(
            name=f"{name}: keypoints",
            origin=origin,
            contents=["$origin/preprocessed", "$origin/keypoints/**"],
        ),
        rrb.Spatial2DView(
            name=f"{name}: entropy",
            origin=origin,
            contents=["$origin/preprocessed", "$origin/entropy/**"],
        ),
        rrb.Spatial2DView(name=f"{name}: input", origin=origin, contents=["$origin/input"]),
        name=name,
    )
