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
when it does not come back; nothing blocks without a timeout.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from ...errors import InputError
from .bottle import Float32, Vocab, to_text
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
    Stamp,
    decode_image,
    decode_sound,
    decode_vector,
    guess_version_from_vector,
    parse_envelope,
    sound_layout,
)
from .nameserver import NameServer, major_version

log = logging.getLogger("speakerloc.yarp")

KINDS = ("vector", "sound", "image")


@dataclass(frozen=True)
class StreamItem:
    """One decoded message: ``value`` is an ndarray (vector, image) or ``(samples, sr)``."""

    value: object
    stamp: Stamp | None
    arrival: float


class StreamReader:
    """Background reader of one output port, keeping the last ``maxlen`` items."""

    def __init__(self, port: str, kind: str, *, maxlen: int = 512):
        if kind not in KINDS:
            raise InputError(f"stream kind must be one of {KINDS}, got {kind!r}")
        self.port, self.kind = port, kind
        self._items: collections.deque[StreamItem] = collections.deque(maxlen=maxlen)
        self._cond = threading.Condition()
        self._closed = threading.Event()
        self.error: BaseException | None = None
        self.received = 0

    def _push(self, item: StreamItem) -> None:
        with self._cond:
            self._items.append(item)
            self.received += 1
            self._cond.notify_all()

    def _fail(self, exc: BaseException) -> None:
        with self._cond:
            self.error = exc
            self._cond.notify_all()

    def get(self, timeout: float) -> StreamItem | None:
        """The oldest unread item, waiting up to ``timeout`` s; ``None`` if none came.

        Raises the reader's typed error once its queue is empty and the stream has failed.
        """
        deadline = time.monotonic() + timeout
        with self._cond:
            while not self._items:
                if self.error is not None:
                    raise self.error
                left = deadline - time.monotonic()
                if left <= 0 or self._closed.is_set():
                    return None
                self._cond.wait(left)
            return self._items.popleft()

    def drain(self) -> list[StreamItem]:
        """Every unread item, oldest first (raises the stream's error if it failed empty)."""
        with self._cond:
            out = list(self._items)
            self._items.clear()
            if not out and self.error is not None:
                raise self.error
            return out

    def close(self) -> None:
        self._closed.set()
        with self._cond:
            self._cond.notify_all()


class Transport(ABC):
    """What :class:`~speakerloc.robot.yarp.YarpRobot` needs from a YARP network."""

    name: str = "?"
    #: Major YARP version whose wire format this transport speaks with the peer.
    wire_version: int = 3
    #: The peer name server's version string, when it told us.
    peer_version: str | None = None

    @abstractmethod
    def open_stream(self, port: str, kind: str, *, local: str) -> StreamReader:
        """Start reading output port ``port`` (``kind`` in vector, sound, image)."""

    #: The Sound wire layout seen on the first sound message (:data:`.messages.SOUND_LAYOUTS`).
    sound_layout: str | None = None

    @abstractmethod
    def rpc(self, port: str, bottle: list, *, local: str,
            assume_version: int | None = None) -> list:
        """Send a command Bottle to an RPC port and return the reply Bottle.

        ``assume_version`` is the YARP major version implied by the protocol of the command
        (thrift ControlBoardMsgs: 4, vocab control-board RPC: 3); the pure client uses it for
        the Bottle float tags only while the peer's own version is still unknown. A port that
        acknowledges without replying, or stays silent past the timeout, raises
        :class:`~.errors.YarpNoReplyError`.
        """

    def forget(self, port: str) -> None:  # noqa: B027 - nothing cached by default
        """Drop the cached RPC connection to ``port`` (after a failed protocol probe)."""

    @abstractmethod
    def exists(self, port: str) -> bool:
        """Whether the name server knows ``port``."""

    @abstractmethod
    def close(self) -> None:
        """Release every connection and port."""

    def describe(self) -> str:
        peer = f"peer YARP {self.peer_version}" if self.peer_version else "peer version unknown"
        return f"{self.name} transport, YARP {self.wire_version}.x wire format ({peer})"


def _decode(kind: str, payload: bytes, version: int):
    if kind == "vector":
        return decode_vector(payload, version=version)
    if kind == "sound":
        return decode_sound(payload, version=version)
    return decode_image(payload)


# ---------------------------------------------------------------------------------------------
# pure-Python client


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
        for s in self._streams:
            s.close()
        self._streams.clear()
        with self._lock:
            for c in self._rpc.values():
                c.close()
            self._rpc.clear()


def _has_float(values) -> bool:
    for v in values:
        if isinstance(v, (list, tuple)):
            if _has_float(v):
                return True
        elif isinstance(v, (float, np.floating)):
            return True
    return False


# ---------------------------------------------------------------------------------------------
# official bindings


def with_deadline(fn, timeout: float, what: str):
    """Run the blocking call ``fn()`` in a worker thread; its result, or a typed error after
    ``timeout`` s (the bindings' ``write``/``connect`` have no timeout of their own and block
    for ever on a peer that acknowledges without replying). The worker is left behind as a
    daemon thread; the caller must discard whatever object it was using."""
    box: dict = {}
    done = threading.Event()

    def run():
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed to the caller
            box["error"] = exc
        finally:
            done.set()

    threading.Thread(target=run, name=f"yarp-deadline {what}", daemon=True).start()
    if not done.wait(timeout):
        raise YarpNoReplyError(f"{what}: no answer within {timeout:g} s")
    if "error" in box:
        raise box["error"]
    return box.get("value")


def bindings_available() -> bool:
    """Whether the official ``yarp`` Python bindings import."""
    try:
        import yarp
    except ImportError:
        return False
    # a folder named yarp on sys.path imports as an empty namespace package: not the bindings
    return hasattr(yarp, "Network") and hasattr(yarp, "BufferedPortSound")


def to_yarp_bottle(yarp, values, out=None):
    """Python values (:mod:`.bottle` types) to a ``yarp.Bottle``."""
    b = yarp.Bottle() if out is None else out
    for v in values:
        if isinstance(v, Vocab):
            b.addVocab32(str(v)) if hasattr(b, "addVocab32") else b.addVocab(yarp.Vocab_encode(str(v)))
        elif isinstance(v, str):
            b.addString(v)
        elif isinstance(v, bool) or isinstance(v, (int, np.integer)):
            b.addInt32(int(v)) if hasattr(b, "addInt32") else b.addInt(int(v))
        elif isinstance(v, Float32):
            b.addFloat32(float(v))
        elif isinstance(v, (float, np.floating)):
            b.addFloat64(float(v)) if hasattr(b, "addFloat64") else b.addDouble(float(v))
        elif isinstance(v, (list, tuple)):
            to_yarp_bottle(yarp, v, b.addList())
        else:
            raise InputError(f"cannot put a {type(v).__name__} in a yarp.Bottle")
    return b


def from_yarp_bottle(b) -> list:
    """A ``yarp.Bottle`` to Python values (:mod:`.bottle` types)."""
    out = []
    for i in range(b.size()):
        v = b.get(i)
        if v.isList():
            out.append(from_yarp_bottle(v.asList()))
        elif v.isVocab32() if hasattr(v, "isVocab32") else v.isVocab():
            out.append(Vocab(v.toString().strip("[]")))
        elif v.isString():
            out.append(v.asString())
        elif v.isInt32() if hasattr(v, "isInt32") else v.isInt():
            out.append(v.asInt32() if hasattr(v, "asInt32") else v.asInt())
        elif v.isInt64() if hasattr(v, "isInt64") else False:
            out.append(v.asInt64())
        elif v.isFloat32() if hasattr(v, "isFloat32") else False:
            out.append(Float32(v.asFloat32()))
        elif v.isFloat64() if hasattr(v, "isFloat64") else v.isDouble():
            out.append(v.asFloat64() if hasattr(v, "asFloat64") else v.asDouble())
        elif v.isBlob():
            out.append(bytes(v.toString(), "latin-1"))
        else:
            out.append(v.toString())
    return out


class _BindingsStream(StreamReader):
    def __init__(self, t: BindingsTransport, port: str, kind: str, *, local: str):
        super().__init__(port, kind)
        y = t.yarp
        self.t, self.local = t, local
        cls = {"vector": y.BufferedPortVector, "sound": y.BufferedPortSound,
               "image": y.BufferedPortImageRgb}[kind]
        self.p = cls()
        if not self.p.open(local):
            raise YarpConnectionError(f"could not open local port {local}")
        try:
            ok = with_deadline(lambda: y.Network.connect(port, local, "tcp"), t.timeout,
                               f"connecting {port} -> {local}")
        except YarpNoReplyError as exc:
            self.p.close()
            raise YarpConnectionError(str(exc)) from exc
        if not ok:
            self.p.close()
            raise PortNotFoundError(f"could not connect {port} -> {local} (is {port} running?)")
        self._thread = threading.Thread(target=self._run, name=f"yarp-bind{port}", daemon=True)
        self._thread.start()

    def _convert(self, msg):
        y = self.t.yarp
        if self.kind == "vector":
            return np.array([msg[i] for i in range(msg.size())], dtype=np.float64)
        if self.kind == "image":
            h, w = msg.height(), msg.width()
            arr = np.zeros((h, w, 3), np.uint8)
            ext = y.ImageRgb()
            ext.resize(w, h)
            ext.setExternal(arr.data, w, h)
            ext.copy(msg)
            return arr
        n, ch = msg.getSamples(), msg.getChannels()
        if hasattr(msg, "sound2VecNonInterleaved"):  # bindings helper (yarp.i): channel-major
            x = np.asarray(msg.sound2VecNonInterleaved(), np.int16).reshape(ch, n)
        else:
            x = np.empty((ch, n), np.int16)
            for c in range(ch):
                x[c] = [msg.get(i, c) for i in range(n)]
        return x, int(msg.getFrequency())

    def _run(self) -> None:
        y = self.t.yarp
        last_check = time.monotonic()
        while not self._closed.is_set():
            msg = self.p.read(False)
            if msg is None:
                if time.monotonic() - last_check > 0.5:
                    last_check = time.monotonic()
                    try:
                        connected = with_deadline(
                            lambda: y.Network.isConnected(self.port, self.local),
                            self.t.timeout, f"checking {self.port}")
                        if not connected:
                            log.warning("lost %s; reconnecting", self.port)
                            connected = with_deadline(
                                lambda: y.Network.connect(self.port, self.local, "tcp"),
                                self.t.timeout, f"reconnecting {self.port}")
                    except YarpNoReplyError:
                        connected = False
                    if not connected:
                        self._fail(PeerGoneError(
                            f"lost {self.port} and could not reconnect within "
                            f"{self.t.timeout:g} s"))
                        break
                self._closed.wait(0.002)
                continue
            st = y.Stamp()
            self.p.getEnvelope(st)
            stamp = Stamp(st.getCount(), st.getTime()) if st.isValid() else None
            try:
                self._push(StreamItem(self._convert(msg), stamp, time.time()))
            except Exception as exc:  # noqa: BLE001
                self._fail(YarpProtocolError(f"could not convert a message from {self.port}: {exc}"))
                break

    def close(self) -> None:
        super().close()
        self._thread.join(timeout=2.0)
        try:
            self.t.yarp.Network.disconnect(self.port, self.local)
        finally:
            self.p.close()


class BindingsTransport(Transport):
    """The official ``yarp`` Python bindings (SWIG), when they import."""

    name = "yarp-bindings"

    def __init__(self, host: str | None = None, port: int | None = None, *, timeout: float = 2.0):
        if not bindings_available():
            raise YarpConnectionError(
                "the official yarp Python bindings are not installed (pip install "
                "yarp-middleware, or use transport='pure')")
        import yarp

        self.yarp = yarp
        self.timeout = float(timeout)
        ns = NameServer(host, port, timeout=timeout)
        self.peer_version = ns.version()
        yarp.Network.init()
        if host is not None and port is not None:
            yarp.Network.setNameServerContact(yarp.Contact(host, int(port))) if hasattr(
                yarp.Network, "setNameServerContact") else None
        if not yarp.Network.checkNetwork(self.timeout):
            raise YarpConnectionError("the yarp bindings cannot reach the name server")
        #: the bindings speak their own library's wire format (and convert floats themselves)
        self.own_version = str(getattr(yarp, "YARP_VERSION", "")) or None
        self.wire_version = int(getattr(yarp, "YARP_VERSION_MAJOR", 0)) or major_version(
            self.own_version or self.peer_version)
        self._streams: list[_BindingsStream] = []
        self._rpc: dict[str, object] = {}
        self._opened = 0
        self._lock = threading.Lock()

    def open_stream(self, port: str, kind: str, *, local: str) -> StreamReader:
        if not self.exists(port):
            raise PortNotFoundError(f"port {port} is not registered with the name server")
        s = _BindingsStream(self, port, kind, local=local)
        self._streams.append(s)
        return s

    def rpc(self, port: str, bottle: list, *, local: str,
            assume_version: int | None = None) -> list:
        y = self.yarp
        with self._lock:
            client = self._rpc.get(port)
            if client is None:
                # a client abandoned after a timeout may still hold its name: number the next
                name = local if self._opened == 0 else f"{local}{self._opened}"
                self._opened += 1
                client = y.RpcClient()
                if not client.open(name):
                    raise YarpConnectionError(f"could not open local port {name}")
                try:
                    ok = with_deadline(lambda: y.Network.connect(name, port, "tcp"),
                                       self.timeout, f"connecting {name} -> {port}")
                except YarpNoReplyError as exc:
                    self._abandon(client)
                    raise YarpConnectionError(str(exc)) from exc
                if not ok:
                    client.close()
                    raise PortNotFoundError(f"could not connect {name} -> {port}")
                self._rpc[port] = client
            reply = y.Bottle()
            cmd = to_yarp_bottle(y, bottle)
            try:
                ok = with_deadline(lambda: client.write(cmd, reply), self.timeout,
                                   f"RPC {to_text(bottle)[:60]} to {port}")
            except YarpNoReplyError as exc:
                self._rpc.pop(port, None)
                self._abandon(client)
                raise YarpNoReplyError(
                    f"{exc}: {port} acknowledged but did not reply (it does not speak the "
                    "protocol of that command) or is stuck") from None
            if not ok:
                self._rpc.pop(port, None)
                self._abandon(client)
                raise PeerGoneError(f"RPC to {port} got no reply (connection lost)")
            return from_yarp_bottle(reply)

    def _abandon(self, client) -> None:
        # interrupt/close may themselves wait on the stuck write: never in the caller's thread
        def close():
            try:
                client.interrupt()
                client.close()
            except Exception:  # noqa: BLE001 - best effort
                pass
        threading.Thread(target=close, name="yarp-abandon-rpc", daemon=True).start()

    def forget(self, port: str) -> None:
        with self._lock:
            client = self._rpc.pop(port, None)
        if client is not None:
            self._abandon(client)

    def exists(self, port: str) -> bool:
        return bool(self.yarp.Network.exists(port, True))

    def close(self) -> None:
        for s in self._streams:
            s.close()
        self._streams.clear()
        with self._lock:
            for c in self._rpc.values():
                c.close()
            self._rpc.clear()


def make_transport(kind: str = "auto", *, host: str | None = None, port: int | None = None,
                   timeout: float = 2.0, version: int | None = None) -> Transport:
    """Pick a transport: ``"bindings"``, ``"pure"``, or ``"auto"`` (bindings if they import)."""
    if kind not in ("auto", "bindings", "pure"):
        raise InputError(f"transport must be 'auto', 'bindings' or 'pure', got {kind!r}")
    if kind == "bindings" or (kind == "auto" and bindings_available() and version is None):
        return BindingsTransport(host, port, timeout=timeout)
    return PureTransport(host, port, timeout=timeout, version=version)
