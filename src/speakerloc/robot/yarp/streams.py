"""What a YARP transport delivers and answers: decoded stream items (:class:`StreamItem`) read by
a :class:`StreamReader`, the :class:`Transport` interface behind which the two clients sit
(:mod:`.pure`, :mod:`.bindings`; pick one with :func:`.transport.make_transport`), and
:func:`with_deadline` for blocking calls that have no timeout of their own."""

from __future__ import annotations

import collections
import logging
import threading
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

from ...errors import InputError
from .errors import (
    YarpNoReplyError,
)
from .messages import (
    Stamp,
)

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


def close_all(streams: list, lock, rpc: dict) -> None:
    """Close a transport's stream readers and cached RPC connections (``rpc`` under ``lock``)."""
    for s in streams:
        s.close()
    streams.clear()
    with lock:
        for c in rpc.values():
            c.close()
        rpc.clear()
