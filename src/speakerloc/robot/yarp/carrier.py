"""The YARP ``tcp`` carrier: connection header, handshake, message framing, port commands.

What was taken from where (robotology/yarp, 3.5.0 unless said otherwise):

- ``doc/yarp_protocol.dox``, section "The tcp carrier": the 8-byte protocol specifier
  ``Y A 0xE4 0x1E 0x00 0x00 R P`` (with acknowledgements) and ``Y A 0x64 0x1E ...`` (without);
  the sender name as a 4-byte little-endian length (counting the NUL) + name + NUL; the 8-byte
  header reply ``Y A B1 B2 0 0 R P``; the index ``Y A 0x0A 0 0 0 R P``, the 10 bytes
  ``LEN 0x01 0xFF x8``, ``LEN`` block lengths and a 4-byte reply length 0; the acknowledgement
  ``Y A B1..B4 R P`` (a length, then that many bytes to discard).
- same file, "Port commands": the 8-byte header ``0 0 0 0 ~ CHAR 0 1`` (``CHAR = d`` for user
  data); ``CHAR = 0`` with a length in the first 4 bytes for a string command.
- ``src/libYARP_os/src/yarp/os/AbstractCarrier.cpp``: ``createYarpNumber`` (7777 + specifier,
  tcp specifier 3, +128 when acks are required), ``defaultSendIndex``/``defaultExpectIndex``
  (the reply-length words are added to the message length), ``defaultSendAck``.
- ``src/libYARP_os/src/yarp/os/impl/PortCommand.cpp``: the binary PortCommand layout.
- ``src/libYARP_os/src/yarp/os/impl/PortCoreOutputUnit.cpp``: streamed messages start with a
  PortCommand; with an envelope (a ``Stamp``) it is a string command ``"D <envelope>"`` (``D``
  = no reply wanted, ``d`` = reply wanted), the envelope in the Bottle text form.
- ``src/libYARP_os/src/yarp/os/impl/PortCoreInputUnit.cpp``: the ``r`` port command reverses
  a connection we opened so that the port *sends* to us; this is how the client reads an
  output port without registering a port of its own or accepting connections. The same
  trick is shown with telnet in ``doc/020_nameserver_and_protocols/yarp_without_yarp.dox``.
- ``src/libYARP_os/src/yarp/os/Carrier.cpp``: ``Carrier::reply`` writes the reply bare (no
  index), so an RPC reply is a self-delimiting Bottle followed by the acknowledgement.

Every socket operation has a timeout; a timeout, a refused connection and a peer that closes
mid-message each raise a typed error (:mod:`.errors`).
"""

from __future__ import annotations

import socket
import struct
import time
from dataclasses import dataclass

from .bottle import ByteReader, TagTable, TruncatedError, encode, read_bottle, tag_table
from .errors import PeerGoneError, YarpConnectionError, YarpNoReplyError, YarpProtocolError

#: ``createStandardHeader`` adds this to the carrier's specifier code.
SPECIFIER_BASE = 7777
TCP_SPECIFIER = 3
ACK_FLAG = 128
#: Largest message we accept (a 640x480 RGB image is 0.9 MB; a 1 s 48 kHz stereo sound 0.2 MB).
MAX_MESSAGE_BYTES = 64 << 20


def yarp_number(n: int) -> bytes:
    """``Y A <int32 little-endian> R P`` (``AbstractCarrier::createYarpNumber``)."""
    return b"YA" + struct.pack("<i", n) + b"RP"


def parse_yarp_number(b: bytes, *, what: str = "header") -> int:
    """Inverse of :func:`yarp_number`; a :class:`YarpProtocolError` for anything else."""
    if len(b) != 8 or b[:2] != b"YA" or b[6:] != b"RP":
        raise YarpProtocolError(f"malformed {what}: expected 'YA....RP', got {bytes(b)!r}")
    return struct.unpack("<i", b[2:6])[0]


def tcp_header(*, ack: bool = True) -> bytes:
    """The 8-byte protocol specifier of the tcp carrier."""
    return yarp_number(SPECIFIER_BASE + TCP_SPECIFIER + (ACK_FLAG if ack else 0))


def sender_name(name: str) -> bytes:
    """The sender-name block: length (counting the NUL), the name, a NUL."""
    raw = name.encode("utf-8") + b"\0"
    return struct.pack("<i", len(raw)) + raw


def port_command(ch: str) -> bytes:
    """A one-character PortCommand header (``d`` = data follows, ``r`` = reverse)."""
    return struct.pack("<i", 0) + b"~" + ch.encode("ascii") + b"\0\x01"


def port_command_text(text: str) -> bytes:
    """A string PortCommand (``CHAR = 0``): header with the length, then the string + NUL."""
    raw = text.encode("utf-8") + b"\0"
    return struct.pack("<i", len(raw)) + b"~\0\0\x01" + raw


def frame(blocks: list[bytes]) -> bytes:
    """Index + blocks of one message (``defaultSendIndex`` then the payload)."""
    if len(blocks) > 255:
        raise YarpProtocolError(f"a YARP message has at most 255 blocks, got {len(blocks)}")
    head = yarp_number(10) + bytes([len(blocks), 1]) + b"\xff" * 8
    lens = b"".join(struct.pack("<i", len(b)) for b in blocks) + struct.pack("<i", 0)
    return head + lens + b"".join(blocks)


def ack() -> bytes:
    """The acknowledgement a receiver sends after each message on an acked connection."""
    return yarp_number(0)


@dataclass(frozen=True)
class Message:
    """One received message: the port command, the envelope text (or ``""``), the payload."""

    command: str
    envelope: str
    payload: bytes


def split_message(data: bytes) -> Message:
    """Split a message body into its PortCommand, envelope and payload."""
    r = ByteReader(data, what="message")
    head = r.take(8)
    if head[4:5] != b"~":
        raise YarpProtocolError(f"malformed message: no port command header, got {head!r}")
    length = struct.unpack("<i", head[:4])[0]
    ch = head[5:6]
    if ch != b"\0":
        return Message(command=ch.decode("latin-1"), envelope="", payload=r.rest())
    if length < 1 or length > r.remaining:
        raise YarpProtocolError(f"malformed message: port command string of length {length}")
    text = r.take(length).rstrip(b"\0").decode("utf-8", errors="replace")
    cmd, _, envelope = text.partition(" ")
    return Message(command=cmd, envelope=envelope.strip(), payload=r.rest())


class Connection:
    """A tcp-carrier connection from this process to one YARP port.

    Parameters
    ----------
    host, port : str, int
        The port's address, as the name server gave it.
    name : str
        The name we announce as the sender (e.g. ``/speakerloc/head/state:i``). It is not
        registered: the connection is ours, not a port's.
    timeout : float
        Seconds allowed for every connect, send and receive.
    ack : bool
        Use the acknowledged variant of the carrier (flow control, and required for replies).
    """

    def __init__(self, host: str, port: int, *, name: str, timeout: float = 2.0, ack: bool = True,
                 target: str = ""):
        self.host, self.port, self.name = host, int(port), name
        self.timeout = float(timeout)
        self.ack = ack
        self.target = target or f"{host}:{port}"
        self._buf = bytearray()
        try:
            self.sock = socket.create_connection((host, self.port), timeout=self.timeout)
        except TimeoutError as exc:
            raise YarpConnectionError(
                f"connecting to {self.target} at {host}:{port} timed out after {self.timeout:g} s"
            ) from exc
        except OSError as exc:
            raise YarpConnectionError(
                f"cannot connect to {self.target} at {host}:{port}: {exc.strerror or exc}"
            ) from exc
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        try:
            self.send(tcp_header(ack=ack) + sender_name(name))
            parse_yarp_number(self.recv_exact(8), what=f"header reply from {self.target}")
        except BaseException:
            self.close()
            raise

    # -- raw io ------------------------------------------------------------------------------
    def send(self, data: bytes) -> None:
        try:
            self.sock.sendall(data)
        except TimeoutError as exc:
            raise YarpConnectionError(
                f"sending to {self.target} timed out after {self.timeout:g} s"
            ) from exc
        except OSError as exc:
            raise PeerGoneError(f"{self.target} closed the connection while we sent: {exc}") from exc

    def recv_exact(self, n: int, *, timeout: float | None = None) -> bytes:
        """Exactly ``n`` bytes, or a typed error (timeout, peer gone)."""
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        while len(self._buf) < n:
            left = deadline - time.monotonic()
            if left <= 0:
                raise YarpConnectionError(
                    f"no data from {self.target} for {self.timeout if timeout is None else timeout:g} s"
                )
            self.sock.settimeout(left)
            try:
                chunk = self.sock.recv(max(65536, n - len(self._buf)))
            except TimeoutError:
                continue
            except OSError as exc:
                mid = " in the middle of a message" if self._buf else ""
                raise PeerGoneError(f"{self.target} dropped the connection{mid}: {exc}") from exc
            if not chunk:
                raise PeerGoneError(
                    f"{self.target} closed the connection"
                    + (" in the middle of a message" if self._buf else "")
                )
            self._buf += chunk
        out = bytes(self._buf[:n])
        del self._buf[:n]
        return out

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:  # pragma: no cover
            pass

    # -- messages ----------------------------------------------------------------------------
    def send_message(self, blocks: list[bytes]) -> None:
        self.send(frame(blocks))

    def read_message(self, *, timeout: float | None = None) -> Message | None:
        """Read one framed message (index + body), acknowledge it, and split it.

        With ``timeout``, wait at most that long for a message to *start* and return ``None``
        if none did (an idle stream); once a message has started, the connection's own
        timeout applies and a stall or a closed socket raises.
        """
        try:
            first = self.recv_exact(8, timeout=timeout)
        except PeerGoneError:
            raise
        except YarpConnectionError:
            if timeout is not None:
                return None  # partial bytes, if any, stay buffered for the next call
            raise
        hlen = parse_yarp_number(first, what=f"message index from {self.target}")
        if hlen != 10:
            raise YarpProtocolError(f"malformed message index from {self.target}: length {hlen}")
        info = self.recv_exact(10)
        n_in, n_out = info[0], info[1]
        lens = struct.unpack(f"<{n_in + n_out}i", self.recv_exact(4 * (n_in + n_out)))
        total = sum(lens)
        if min(lens, default=0) < 0 or total > MAX_MESSAGE_BYTES:
            raise YarpProtocolError(f"malformed message index from {self.target}: blocks {lens}")
        body = self.recv_exact(total)
        if self.ack:
            self.send(ack())
        return split_message(body)

    def expect_ack(self) -> None:
        n = parse_yarp_number(self.recv_exact(8), what=f"acknowledgement from {self.target}")
        if n < 0 or n > MAX_MESSAGE_BYTES:
            raise YarpProtocolError(f"malformed acknowledgement from {self.target}: length {n}")
        if n:
            self.recv_exact(n)

    def reverse(self) -> None:
        """Ask the port to send its output to us on this connection (port command ``r``)."""
        self.send_message([port_command("r")])
        if self.ack:
            self.expect_ack()

    def rpc(self, bottle, *, version: int = 3, timeout: float | None = None) -> list:
        """Send a Bottle as data and read the Bottle the port's owner replies."""
        tags = tag_table(version)
        #: the request's Bottle bytes as sent (for captures and diagnostics)
        self.last_request = encode(bottle, version=version)
        self.send_message([port_command("d"), self.last_request])
        reply = self._read_bottle_stream(tags, timeout=timeout)
        if self.ack:
            self.expect_ack()
        return reply

    def _read_bottle_stream(self, tags: TagTable, *, timeout: float | None) -> list:
        # The reply is a bare Bottle: read until it parses (it is self-delimiting).
        need = 8
        while True:
            self._fill(need, timeout=timeout)
            if need == 8 and self.ack and bytes(self._buf[:8]) == ack():
                # the port's owner wrote no reply, only the carrier's acknowledgement: the
                # command was not understood (a 4.x thrift board given a 3.x vocab Bottle)
                del self._buf[:8]
                raise YarpNoReplyError(
                    f"{self.target} acknowledged the command but sent no reply: it does not "
                    "speak the protocol the command was written in")
            r = ByteReader(bytes(self._buf), what=f"reply from {self.target}")
            try:
                out = read_bottle(r, tags=tags)
            except TruncatedError:
                need = len(self._buf) + 1
                if need > MAX_MESSAGE_BYTES:
                    raise
                continue
            #: the reply's bytes as they came (for captures and diagnostics)
            self.last_reply = bytes(self._buf[: r.pos])
            del self._buf[: r.pos]
            return out

    def _fill(self, n: int, *, timeout: float | None) -> None:
        if len(self._buf) >= n:
            return
        data = self.recv_exact(n, timeout=timeout)
        # recv_exact consumed from _buf; put everything back in order.
        self._buf[:0] = data
