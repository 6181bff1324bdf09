"""Two ways to talk to a YARP network behind one small interface.

- :class:`BindingsTransport`: the official ``yarp`` Python bindings (used when ``import yarp``
  works): real ports named under our prefix (``/speakerloc/...``), connected with
  ``yarp.Network.connect``.
- :class:`PureTransport`: this package's own client of the YARP protocol (:mod:`.nameserver`,
  :mod:`.carrier`, :mod:`.bottle`, :mod:`.messages`), so that ``pip install speakerloc`` reaches
  a robot with nothing else built. It registers no port: it connects to each robot port over
  the tcp carrier and, for output ports, asks the port to reverse the connection and send to
  us (port command ``r``, see :mod:`.carrier`).

Both deliver decoded stream items (:class:`StreamItem`) with their envelope stamp and arrival
time, and answer control-board RPC with plain Python lists (:mod:`.bottle` value types).
Reader threads reconnect (with a warning) when a peer goes away and report a typed error
when it does not come back; nothing blocks without a timeout. The interface and the stream
types are in :mod:`.streams`, the clients in :mod:`.pure` and :mod:`.bindings`;
:func:`make_transport` picks one.
"""

from __future__ import annotations

from ...errors import InputError
from .bindings import BindingsTransport, bindings_available, from_yarp_bottle, to_yarp_bottle
from .pure import PureTransport
from .streams import KINDS, StreamItem, StreamReader, Transport, with_deadline

__all__ = [
    "KINDS", "BindingsTransport", "PureTransport", "StreamItem", "StreamReader", "Transport",
    "bindings_available", "from_yarp_bottle", "make_transport", "to_yarp_bottle", "with_deadline",
]


def make_transport(kind: str = "auto", *, host: str | None = None, port: int | None = None,
                   timeout: float = 2.0, version: int | None = None) -> Transport:
    """Pick a transport: ``"bindings"``, ``"pure"``, or ``"auto"`` (bindings if they import)."""
    if kind not in ("auto", "bindings", "pure"):
        raise InputError(f"transport must be 'auto', 'bindings' or 'pure', got {kind!r}")
    if kind == "bindings" or (kind == "auto" and bindings_available() and version is None):
        return BindingsTransport(host, port, timeout=timeout)
    return PureTransport(host, port, timeout=timeout, version=version)
