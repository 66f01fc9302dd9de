"""A stitch as a Hugin project (``.pto``): cameras, projection, canvas and control points.

:func:`pto_text` writes the project of a :class:`~stitch.types.StitchReport` (a pure function:
report and file names in, text out) that Hugin's ``nona`` renders to our panorama, pixel for
pixel on the same grid, and ``autooptimiser`` refines from its control points. The format is
Hugin's script (``doc/nona.txt``): a ``p`` line (projection, canvas size, field of view, crop
``S`` to our panorama), an ``i`` line per image (rectilinear lens, field of view from the focal
length, yaw/pitch/roll, lens shift d/e from the principal point), ``c`` lines from the inlier
matches, ``v`` lines (the variables ``autooptimiser`` may change) and an ``m`` line.

:data:`PROJECTIONS` is the table of the warpers Hugin can render and how their surface maps to
Hugin's, each checked point by point against Hugin's ``pano_trafo`` (``tests/stitch/test_pto.py``).
Hugin's pixel convention is OpenCV's (integers at pixel centres); its panorama's centre is at
``((w - 1) / 2, (h - 1) / 2)`` (an equirectangular width is made even by Hugin).
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .cameras import MODES, hugin_angles
from .errors import StitchError
from .types import Camera, Canvas, StitchReport
from .warp import SURFACES

__all__ = [
    "PROJECTIONS",
    "HuginProjection",
    "Layout",
    "check_pto",
    "hugin_layout",
    "parse_pto",
    "pto_text",
    "pto_warpers",
]

_IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
#: OpenCV's stereographic frame to Hugin's: its +y (the centre) to +z, +z to +x, +x to +y.
_STEREOGRAPHIC = ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))


@dataclass(frozen=True)
class HuginProjection:
    """How one of our projection surfaces is drawn by Hugin.

    Attributes
    ----------
    code : int
        Hugin's projection number (the ``p`` line's ``f``).
    name : str
        Hugin's name of it.
    fov : {"angle", "tangent", "stereographic"}
        How Hugin's field of view follows from a width ``w`` and its scale ``s``: ``w / s``,
        ``2 atan(w / 2s)`` or ``4 atan(w / 4s)`` radians.
    frame : (3, 3) tuple
        Rotation from our panorama frame to Hugin's (OpenCV's stereographic surface is centred
        on +y, Hugin's on +z).
    scale : float
        Hugin's scale over the warper's (OpenCV's stereographic radius is ``s tan(a / 2)``,
        Hugin's ``2 s tan(a / 2)``).
    centre_v : float
        Our surface's v, over the scale, at Hugin's centre row (pi / 2 for spherical: OpenCV's
        v starts at the zenith).
    yaw_placed : bool
        Whether a yaw is a horizontal shift (cylinder-like): the canvas is then our width and
        the cameras turned to it; otherwise Hugin's canvas is centred on the frame's axis and
        cropped.
    even_width : bool
        Whether Hugin keeps only even widths (equirectangular).
    """

    code: int
    name: str
    fov: str
    frame: tuple[tuple[float, float, float], ...] = _IDENTITY
    scale: float = 1.0
    centre_v: float = 0.0
    yaw_placed: bool = False
    even_width: bool = False


#: Warpers Hugin renders, by ``cv2.PyRotationWarper`` type. The others (fisheye, which OpenCV
#: centres on the zenith and mirrors; transverse Mercator, compressed planes and Panini, which
#: are OpenCV's own formulas) have no Hugin equivalent.
PROJECTIONS: dict[str, HuginProjection] = {
    "spherical": HuginProjection(
        2, "equirectangular", "angle", centre_v=math.pi / 2, yaw_placed=True, even_width=True
    ),
    "cylindrical": HuginProjection(1, "cylindrical", "angle", yaw_placed=True),
    "plane": HuginProjection(0, "rectilinear", "tangent"),
    "mercator": HuginProjection(5, "mercator", "angle", yaw_placed=True),
    "stereographic": HuginProjection(4, "stereographic", "stereographic", frame=_STEREOGRAPHIC, scale=0.5),
}

#: Largest field of view Hugin takes, by :attr:`HuginProjection.fov`, in degrees.
MAX_FOV = {"angle": 360.0, "tangent": 179.0, "stereographic": 359.0}
#: The ``p`` line's output format (Hugin's default: one TIFF per image, for enblend).
OUTPUT_FORMAT = 'n"TIFF_m c:LZW r:CROP"'


def pto_warpers() -> list[str]:
    """The ``--warper`` names (OpenCV's and Hugin's) whose projection Hugin renders."""
    return [name for name, surface in SURFACES.items() if surface.opencv in PROJECTIONS]


def check_pto(mode: str, warper: str | None) -> HuginProjection:
    """The Hugin projection of a stitch with ``--mode mode --warper warper`` (None: the mode's).

    Raises
    ------
    StitchError
        For scans (affine cameras, which Hugin does not model) and for warpers Hugin cannot
        render, naming the ones that work.
    """
    if MODES[mode].model == "affine":
        raise StitchError(
            f"--pto needs --mode panorama: Hugin models rotating cameras, and --mode {mode} fits affine "
            "ones (flat material); drop --pto or stitch with --mode panorama"
        )
    name = warper or MODES[mode].warper
    surface = SURFACES[name].opencv
    if surface not in PROJECTIONS:
        raise StitchError(
            f"--pto: Hugin has no {name} projection (--warper {name}); use --warper "
            f"{', '.join(pto_warpers())}, or drop --pto"
        )
    return PROJECTIONS[surface]


@dataclass(frozen=True)
class Layout:
    """Hugin's panorama holding ours.

    Attributes
    ----------
    width, height : int
        Hugin's canvas.
    fov_deg : float
        Its horizontal field of view.
    crop : (int, int, int, int)
        ``S`` (left, right, top, bottom; right and bottom exclusive): our panorama on it.
    turn : (3, 3) ndarray
        Rotation of every camera from our frame to Hugin's.
    residual_px : float
        Vertical offset Hugin's grid keeps from ours (at most 0.25 px, equirectangular only).
    """

    width: int
    height: int
    fov_deg: float
    crop: tuple[int, int, int, int]
    turn: np.ndarray
    residual_px: float


def _fov(kind: str, width: float, scale: float) -> float:
    """Hugin's field of view (degrees) of ``width`` pixels at ``scale`` (:attr:`HuginProjection.fov`)."""
    if kind == "tangent":
        angle = 2 * math.atan(width / (2 * scale))
    elif kind == "stereographic":
        angle = 4 * math.atan(width / (4 * scale))
    else:
        angle = width / scale
    return min(math.degrees(angle), MAX_FOV[kind])


def _yaw(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def hugin_layout(projection: HuginProjection, canvas: Canvas) -> Layout:
    """Hugin's canvas, field of view, crop and camera turn that put ``canvas`` on Hugin's grid.

    Our panorama pixel ``(i, j)`` is surface point ``(u, v) = corner + (i, j)``; Hugin's pixel
    ``(X, Y)`` is ``(u + (W - 1) / 2, v - centre_v * scale + (H - 1) / 2)`` after a yaw that
    shifts ``u`` by ``scale * yaw`` on the cylinder-like surfaces.
    """
    (x0, y0), (h, w), s = canvas.corner, canvas.size, canvas.scale
    if projection.yaw_placed:  # turn the cameras so that Hugin's canvas is our width, no side crop
        width = w + (1 if projection.even_width and w % 2 else 0)
        yaw = -(x0 + (width - 1) / 2) / s
        left = 0
    else:
        half = max(-x0, x0 + w - 1, 0)
        width, yaw, left = 2 * half + 1, 0.0, x0 + half
    t = y0 - projection.centre_v * s  # our top row, relative to Hugin's centre row
    k = math.ceil(max(-t, t + h - 1, 0.0))
    half_h = min((k, k + 0.5), key=lambda c: abs(round(t + c) - (t + c)))
    top = round(t + half_h)
    height = round(2 * half_h + 1)
    fov = _fov(projection.fov, width, s * projection.scale)
    turn = _yaw(yaw) @ np.array(projection.frame)
    return Layout(width, height, fov, (left, left + w, top, top + h), turn, abs(top - (t + half_h)))


def _number(x: float) -> str:
    text = f"{x:.8f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def _image_line(camera: Camera, turn: np.ndarray, file: str) -> str:
    if abs(camera.aspect - 1.0) > 1e-6:
        raise StitchError(
            f"--pto: {camera.image}'s camera has non-square pixels (aspect {camera.aspect:g}), which "
            "Hugin's lenses cannot hold; drop --pto"
        )
    if '"' in file:
        raise StitchError(f'--pto: Hugin cannot name the file {file} (it holds a "); rename it')
    h, w = camera.size
    fov = math.degrees(2 * math.atan(w / (2 * camera.focal_px)))
    yaw, pitch, roll = hugin_angles(turn @ np.array(camera.rotation))
    d = camera.principal_point[0] - (w - 1) / 2  # Hugin's lens shift: the axis is at the centre + (d, e)
    e = camera.principal_point[1] - (h - 1) / 2
    fields = [
        f"w{w}",
        f"h{h}",
        "f0",
        f"v{_number(fov)}",
        "Ra0 Rb0 Rc0 Rd0 Re0 Eev0 Er1 Eb1",
        f"r{_number(roll)}",
        f"p{_number(pitch)}",
        f"y{_number(yaw)}",
        "TrX0 TrY0 TrZ0 Tpy0 Tpp0 j0 a0 b0 c0",
        f"d{_number(d)}",
        f"e{_number(e)}",
        "g0 t0 Va1 Vb0 Vc0 Vd0 Vx0 Vy0 Vm5",
        f'n"{file}"',
    ]
    return "i " + " ".join(fields)


def pto_text(report: StitchReport, files: Sequence[str]) -> str:
    """The Hugin project of a panorama stitch.

    Parameters
    ----------
    report : StitchReport
        Of a panorama-mode stitch, with its cameras, canvas and control points.
    files : sequence of str
        The file of each used image (``report.cameras``' order) as the project names it:
        relative to the project's folder, or absolute.

    Returns
    -------
    str
        The project: ``nona -o OUT -m TIFF project.pto`` renders our panorama's grid (the
        ``p`` line's crop), ``autooptimiser -a`` refines it.

    Raises
    ------
    StitchError
        For scans, a warper Hugin cannot render (:func:`check_pto`), a camera Hugin cannot
        hold, or a file count that is not the camera count.
    """
    projection = check_pto(report.mode, report.warper)
    if report.canvas is None or len(files) != len(report.cameras):
        raise StitchError(
            f"--pto: {len(files)} files for {len(report.cameras)} cameras; give one file per used image"
        )
    layout = hugin_layout(projection, report.canvas)
    left, right, top, bottom = layout.crop
    lines = [
        "# hugin project file",
        "#hugin_ptoversion 2",
        f"# ahfd stitch: {report.mode}, {report.warper} (Hugin's {projection.name}), "
        f"{report.size[1]} x {report.size[0]} px",
        f"p f{projection.code} w{layout.width} h{layout.height} v{_number(layout.fov_deg)} "
        f"E0 R0 S{left},{right},{top},{bottom} {OUTPUT_FORMAT}",
        "m i0",
        "",
        "# image lines",
        *(_image_line(c, layout.turn, f) for c, f in zip(report.cameras, files, strict=True)),
        "",
        "# variables to optimise: the orientation of every image but the first",
        *(f"v y{k} p{k} r{k}" for k in range(1, len(report.cameras))),
        "v",
        "",
        "# control points: inlier matches",
    ]
    for cp in report.control_points:
        a, b = cp.images
        lines += [
            f"c n{a} N{b} x{_number(p[0])} y{_number(p[1])} X{_number(q[0])} Y{_number(q[1])} t0"
            for p, q in zip(cp.first.tolist(), cp.second.tolist(), strict=True)
        ]
    lines += ["", "#hugin_optimizeReferenceImage 0", ""]
    return "\n".join(lines)


_FIELD = re.compile(r'([A-Za-z]+)("[^"]*"|[^\s"]*)')


def parse_pto(text: str) -> dict[str, list[dict[str, str]]]:
    """The ``p``, ``i``, ``c``, ``v`` and ``m`` lines of a project: per kind, one ``{field: value}``
    per line (values as written, quotes removed; a ``v`` line's values are image numbers)."""
    out: dict[str, list[dict[str, str]]] = {k: [] for k in "picvm"}
    for line in text.splitlines():
        kind, _, rest = line.partition(" ")
        if kind in out:
            out[kind].append({key: value.strip('"') for key, value in _FIELD.findall(rest)})
    return out
