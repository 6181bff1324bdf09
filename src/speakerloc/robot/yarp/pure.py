"""This package's own client of the YARP protocol (:class:`PureTransport`): :mod:`.nameserver`,
:mod:`.carrier`, :mod:`.bottle`, :mod:`.messages`, so that ``pip install speakerloc`` reaches a
robot with nothing else built. It registers no port: it connects to each robot port over the
tcp carrier and, for output ports, asks the port to reverse the connection and send to us (port
command ``r``, see :mod:`.carrier`)."""

from __future__ import annotations

import threading
import time

import numpy as np

from .bottle import to_text
from .carrier import Connection
from .errors import (
    PeerGoneError,
    PortNotFoundError,
    YarpConnectionError,
    YarpError,
    YarpNoReplyError,
    YarpProtocolError,
)
from .messages import (
    decode_image,
    decode_sound,
    decode_vector,
    guess_version_from_vector,
    parse_envelope,
    sound_layout,
)
from .nameserver import NameServer, major_version
from .streams import StreamItem, StreamReader, Transport, close_all, log


def _decode(kind: str, payload: bytes, version: int):
    if kind == "vector":
        return decode_vector(payload, version=version)
    if kind == "sound":
        return decode_sound(payload, version=version)
    return decode_image(payload)


class _PureStream(StreamReader):
    def __init__(self, transport: PureTransport, port: str, kind: str, *, local: str,
                 reconnects: int):
        super().__init__(port, kind)
        self.t, self.local, self.reconnects = transport, local, reconnects
        self.conn: Connection | None = None
        self._connect()  # first connection in the caller's thread: faults surface at once
        self._thread = threading.Thread(target=self._run, name=f"yarp-read{port}", daemon=True)
        self._thread.start()

    def _connect(self) -> None:
        c = self.t.ns.query(self.port)
        conn = Connection(c.host, c.port, name=self.local, timeout=self.t.timeout,
                          target=self.port)
        try:
            conn.reverse()
        except BaseException:
            conn.close()
            raise
        self.conn = conn

    def _run(self) -> None:
        failures = 0
        while not self._closed.is_set():
            try:
                if self.conn is None:
                    self._connect()
                    log.warning("reconnected to %s", self.port)
                msg = self.conn.read_message(timeout=0.25)
                if msg is None:
                    continue
                failures = 0
                if msg.command not in ("d", "D"):
                    continue  # a port command (e.g. "q" on shutdown) is not data
                if self.kind == "vector" and self.t.wire_version is None:
                    self.t.detect_from_vector(msg.payload)
                if self.kind == "sound" and self.t.sound_layout is None:
                    self.t.sound_layout = sound_layout(msg.payload)
                value = _decode(self.kind, msg.payload, self.t.wire_version or 3)
                self._push(StreamItem(value, parse_envelope(msg.envelope), time.time()))
            except YarpProtocolError as exc:
                self._fail(exc)
                break
            except (YarpConnectionError, PortNotFoundError) as exc:
                if self._closed.is_set():
                    break
                if self.conn is not None:
                    self.conn.close()
                    self.conn = None
                failures += 1
                if failures > self.reconnects:
                    self._fail(PeerGoneError(
                        f"lost {self.port} and could not reconnect after {self.reconnects} "
                        f"tries: {exc}"))
                    break
                log.warning("lost %s (%s); reconnecting (%d/%d)", self.port, exc, failures,
                            self.reconnects)
                self._closed.wait(min(0.2 * 2 ** (failures - 1), 1.0))
            except Exception as exc:  # noqa: BLE001 - a reader thread must report, not die
                self._fail(YarpError(f"reader of {self.port} failed: {exc!r}"))
                break
        if self.conn is not None:
            self.conn.close()

    def close(self) -> None:
        super().close()
        if self.conn is not None:
            self.conn.close()
        self._thread.join(timeout=2.0)


class PureTransport(Transport):
    """The pure-Python YARP client (no compiled YARP needed).

    Parameters
    ----------
    host, port : str, int, optional
        Name server address (default :func:`~.nameserver.find_name_server`).
    timeout : float
        Seconds for every socket operation.
    version : int, optional
        Force the wire format (3 or 4); default: ask the name server, else 3.
    reconnects : int
        How many times a stream reader reconnects before reporting :class:`PeerGoneError`.
    """

    name = "pure-python"

    def __init__(self, host: str | None = None, port: int | None = None, *,
                 timeout: float = 2.0, version: int | None = None, reconnects: int = 3):
        self.timeout = float(timeout)
        self.ns = NameServer(host, port, timeout=timeout)
        self.peer_version = self.ns.version()  # also proves the server is there
        #: None until known: yarpserver 3.5 does not answer "version", so the first
        #: head-state Vector decides (its list tag is LIST+FLOAT64: 266 in 3.x, 276 in 4.x).
        self.wire_version: int | None = (
            version if version is not None
            else (major_version(self.peer_version) if self.peer_version else None))
        self.version_source = ("forced" if version is not None
                               else "name server" if self.peer_version else None)
        self.reconnects = int(reconnects)
        self._streams: list[_PureStream] = []
        self._rpc: dict[str, Connection] = {}
        self._lock = threading.Lock()

    def detect_from_vector(self, payload: bytes) -> None:
        """Set the wire version from a float64 Vector's list tag (first vector seen)."""
        v = guess_version_from_vector(payload)
        if v is None:
            raise YarpProtocolError(
                "cannot tell the peer's YARP version: the first vector has an unknown list tag "
                f"{payload[:4].hex()} (expected 266 for YARP 3.x or 276 for 4.x doubles); "
                "pass version=3 or version=4")
        self.wire_version, self.version_source = v, "vector tag"
        log.info("peer speaks the YARP %d.x wire format (from a Vector's tag); so do we", v)

    def describe(self) -> str:
        if self.wire_version is None:
            return f"{self.name} transport, YARP wire version not known yet (no vector read)"
        src = f" (from the {self.version_source})" if self.version_source else ""
        peer = f", peer yarpserver {self.peer_version}" if self.peer_version else ""
        return f"{self.name} transport, YARP {self.wire_version}.x wire format{src}{peer}"

    def open_stream(self, port: str, kind: str, *, local: str) -> StreamReader:
        s = _PureStream(self, port, kind, local=local, reconnects=self.reconnects)
        self._streams.append(s)
        return s

    def note_version(self, version: int, source: str) -> None:
        """Set the wire version from another observation (when it was not known yet)."""
        if self.wire_version is None:
            self.wire_version, self.version_source = int(version), source
            log.info("peer speaks the YARP %d.x wire format (from the %s)", version, source)

    def rpc(self, port: str, bottle: list, *, local: str,
            assume_version: int | None = None) -> list:
        version = self.wire_version
        if version is None:
            if assume_version is None and _has_float(bottle):
                raise YarpProtocolError(
                    f"cannot send {to_text(bottle)[:60]} to {port}: it holds floating-point "
                    "values and the peer's YARP version (hence its Bottle float tags) is not "
                    "known yet; read a head-state vector first or pass version=3/4")
            # without floats the bytes are the same in 3.x and 4.x
            version = assume_version or 3
        with self._lock:
            for attempt in (0, 1):
                conn = self._rpc.get(port)
                if conn is None:
                    c = self.ns.query(port)
                    conn = Connection(c.host, c.port, name=local, timeout=self.timeout,
                                      target=port)
                    self._rpc[port] = conn
                try:
                    reply = conn.rpc(bottle, version=version)
                except YarpNoReplyError:
                    raise
                except PeerGoneError:
                    self.forget(port)
                    if attempt:
                        raise
                    log.warning("RPC connection to %s dropped; reconnecting once", port)
                    continue
                except YarpConnectionError as exc:
                    # a timeout: the connection may hold half a reply, never reuse it
                    self.forget(port)
                    raise YarpNoReplyError(
                        f"{port} sent no reply to {to_text(bottle)[:60]} within "
                        f"{self.timeout:g} s ({exc})") from exc
                if self.wire_version is None and assume_version is not None:
                    self.note_version(assume_version, "control-board protocol")
                return reply
        raise AssertionError("unreachable")  # pragma: no cover

    def forget(self, port: str) -> None:
        conn = self._rpc.pop(port, None)
        if conn is not None:
            conn.close()

    def exists(self, port: str) -> bool:
        try:
            self.ns.query(port)
            return True
        except PortNotFoundError:
            return False

    def close(self) -> None:
        close_all(self._streams, self._lock, self._rpc)


def _has_float(values) -> bool:
    for v in values:
        if isinstance(v, (list, tuple)):
            if _has_float(v):
                return True
        elif isinstance(v, (float, np.floating)):
            return True
    return False
