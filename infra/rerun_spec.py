"""The ``--rerun`` spec: where a recording goes, parsed and checked at the boundary.

:func:`parse_rerun_spec` turns ``off``, ``spawn``, ``save:PATH.rrd`` or ``connect[:URL]``
into a :class:`RerunSink` (None for ``off``), with the viewer URL completed to its
gRPC form; :func:`endpoint` gives the host and port a ``connect`` URL reaches.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal
from urllib.parse import urlsplit

from ahfd.errors import InvalidParameterError

from .rerun_worker import SPAWN_PORT

__all__ = ["DEFAULT_URL", "SPEC_FORMS", "RerunSink", "endpoint", "parse_rerun_spec"]

#: Where ``connect`` streams by default (also the viewer ``spawn`` starts).
DEFAULT_URL = f"rerun+http://127.0.0.1:{SPAWN_PORT}/proxy"
#: The accepted forms, for error messages.
SPEC_FORMS = "off, spawn, save:PATH.rrd or connect:URL (e.g. connect:rerun+http://127.0.0.1:9876/proxy)"
_SCHEMES = {"rerun": 443, "rerun+http": 80, "rerun+https": 443}


@dataclass(frozen=True)
class RerunSink:
    """Where a :class:`RerunObserver` sends its data, as parsed from a spec.

    Attributes
    ----------
    kind : {"spawn", "save", "connect"}
    target : str
        The ``.rrd`` path for ``save``, the gRPC URL for ``connect``, ``""`` for ``spawn``.
    """

    kind: Literal["spawn", "save", "connect"]
    target: str = ""

    @property
    def path(self) -> Path | None:
        """The recording file of a ``save`` sink, else None."""
        return Path(self.target) if self.kind == "save" else None

    def __str__(self) -> str:
        return f"{self.kind}:{self.target}" if self.target else self.kind


def parse_rerun_spec(spec: str | None) -> RerunSink | None:
    """Parse ``off``, ``spawn``, ``save:PATH.rrd`` or ``connect[:URL]``.

    Parameters
    ----------
    spec : str or None
        None, ``""`` and ``"off"`` mean no logging.

    Returns
    -------
    RerunSink or None

    Raises
    ------
    InvalidParameterError
        Naming the accepted forms, for anything else.
    """
    text = (spec or "").strip()
    kind, sep, target = text.partition(":")
    kind = kind.lower()
    if kind in ("", "off", "none") and not sep:
        return None
    if kind == "spawn" and not target:
        return RerunSink("spawn")
    if kind == "save":
        path = Path(target).expanduser()
        if not target or path.suffix != ".rrd":
            raise InvalidParameterError(
                f"rerun={spec!r} is invalid: save needs a .rrd file name, e.g. save:out/run.rrd"
            )
        return RerunSink("save", str(path))
    if kind == "connect":
        return RerunSink("connect", _grpc_url(spec or "", target))
    raise InvalidParameterError(f"rerun={spec!r} is invalid: use {SPEC_FORMS}")


def _grpc_url(spec: str, target: str) -> str:
    """The full gRPC URL of ``connect:target``."""
    if not target:
        return DEFAULT_URL
    bare = "://" not in target
    parts = urlsplit(f"rerun+http://{target}" if bare else target)
    try:
        port = parts.port
    except ValueError:
        port = -1
    valid = parts.scheme in _SCHEMES and parts.hostname and port != -1
    if not valid or parts.path not in ("", "/", "/proxy"):
        raise InvalidParameterError(
            f"rerun={spec!r} is invalid: connect needs a viewer URL rerun+http://HOST:PORT/proxy "
            f"(also rerun:// or rerun+https://), or HOST[:PORT]"
        )
    netloc = f"{parts.netloc}:{SPAWN_PORT}" if bare and port is None else parts.netloc
    return f"{parts.scheme}://{netloc}/proxy"


def endpoint(url: str) -> tuple[str, int]:
    """The host and port of a viewer URL (the scheme's default port when it names none)."""
    parts = urlsplit(url)
    return parts.hostname or "127.0.0.1", parts.port or _SCHEMES.get(parts.scheme, 80)
