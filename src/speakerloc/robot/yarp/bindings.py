"""The official ``yarp`` Python bindings as a transport (:class:`BindingsTransport`, used when
``import yarp`` works): real ports named under our prefix (``/speakerloc/...``), connected with
``yarp.Network.connect``."""

from __future__ import annotations

import threading
import time

import numpy as np

from ...errors import InputError
from .bottle import Float32, Vocab, to_text
from .errors import (
    PeerGoneError,
    PortNotFoundError,
    YarpConnectionError,
    YarpNoReplyError,
    YarpProtocolError,
)
from .messages import (
    Stamp,
)
from .nameserver import NameServer, major_version
from .streams import StreamItem, StreamReader, Transport, close_all, log, with_deadline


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
        close_all(self._streams, self._lock, self._rpc)
