"""Query a YARP name server over its text protocol, and detect the peer's YARP version.

What was taken from where (robotology/yarp):

- ``doc/020_nameserver_and_protocols/yarp_without_yarp.dox``, "Talking to the name server":
  connect to the server's socket, send ``CONNECT <name>`` (answered ``Welcome <name>``), then
  ``d`` and ``query /port`` on separate lines; the answer is
  ``registration name /read ip 127.0.0.1 port 10002 type tcp`` and ``*** end of message``.
  The default server socket is 10000.
- ``example/external/python/yarprpc.py`` and ``find_name_server.py`` (3.5.0): the same
  exchange from Python, and where the server's address is kept
  (a ``yarp.conf`` with one line ``<ip> <port> yarp``; that example's folders are deprecated,
  current YARP keeps it in ``$XDG_CONFIG_HOME/yarp`` = ``~/.config/yarp``; ``YARP_CONF``
  moves the folder).
- ``src/libYARP_os/src/yarp/os/impl/NameServer.cpp`` (3.5.0): the classic name server answers
  ``version`` with ``version <YARP_VERSION>``. The ``yarpserver`` of 3.5 (libYARP_serversql)
  does NOT: tried against the real 3.5 server, it answers nothing, so :class:`.PureTransport`
  then takes the version from the first head-state Vector's list tag instead (see
  :func:`.messages.guess_version_from_vector`). The major version picks the Bottle float tags
  (:mod:`.bottle`).
"""

from __future__ import annotations

import os
import re
import socket
import time
from dataclasses import dataclass
from pathlib import Path

from .errors import PortNotFoundError, YarpConnectionError, YarpProtocolError

DEFAULT_PORT = 10000
_REG = re.compile(r"registration name (\S+) ip (\S+) port (\S+) type (\S+)")


@dataclass(frozen=True)
class Contact:
    """Where a port lives."""

    name: str
    host: str
    port: int
    carrier: str


def find_name_server() -> tuple[str, int]:
    """The name server's address: ``$SPEAKERLOC_YARP_SERVER`` ("host:port"), the YARP config
    file, else ``127.0.0.1:10000``."""
    env = os.environ.get("SPEAKERLOC_YARP_SERVER")
    if env:
        host, _, port = env.rpartition(":")
        return (host or "127.0.0.1"), int(port)
    namespace = os.environ.get("YARP_NAMESPACE", "/root").strip("/").replace("/", "_") or "root"
    dirs = []
    if os.environ.get("YARP_CONF"):
        dirs.append(Path(os.environ["YARP_CONF"]))
    dirs.append(Path(os.environ.get("XDG_CONFIG_HOME", Path.home() / ".config")) / "yarp")
    for d in dirs:
        for name in (f"_{namespace}.conf", f"{namespace}.conf", "yarp.conf"):
            p = d / name
            if p.is_file():
                parts = p.read_text(errors="replace").split()
                if len(parts) >= 2 and parts[1].isdigit():
                    return parts[0], int(parts[1])
    return "127.0.0.1", DEFAULT_PORT


class NameServer:
    """A YARP name server, reached with one short text-mode connection per request.

    Parameters
    ----------
    host, port : str, int
        The server's address (default: :func:`find_name_server`).
    timeout : float
        Seconds for connect and for each reply; a silent or absent server raises
        :class:`YarpConnectionError` within it.
    """

    def __init__(self, host: str | None = None, port: int | None = None, *, timeout: float = 2.0):
        if host is None or port is None:
            h, p = find_name_server()
            host, port = host or h, port or p
        self.host, self.port, self.timeout = host, int(port), float(timeout)

    def __repr__(self) -> str:
        return f"NameServer({self.host!r}, {self.port})"

    def request(self, command: str) -> list[str]:
        """Send one text command; return the reply lines before ``*** end of message``."""
        where = f"YARP name server at {self.host}:{self.port}"
        try:
            sock = socket.create_connection((self.host, self.port), timeout=self.timeout)
        except TimeoutError as exc:
            raise YarpConnectionError(
                f"{where} did not answer within {self.timeout:g} s (is `yarpserver` running? "
                "check `yarp detect`)"
            ) from exc
        except OSError as exc:
            raise YarpConnectionError(
                f"cannot reach the {where}: {exc.strerror or exc} (is `yarpserver` running? "
                "check `yarp detect` or set SPEAKERLOC_YARP_SERVER=host:port)"
            ) from exc
        with sock:
            deadline = time.monotonic() + self.timeout
            try:
                sock.sendall(b"CONNECT /speakerloc/nameclient\n")
                buf = b""
                while b"\n" not in buf:
                    buf += self._recv(sock, deadline, where)
                welcome, _, buf = buf.partition(b"\n")
                if not welcome.startswith(b"Welcome"):
                    raise YarpProtocolError(
                        f"{where} is not a YARP port: it answered {welcome[:80]!r} to CONNECT"
                    )
                sock.sendall(b"d\n" + command.encode("utf-8") + b"\n")
                while b"*** end of message" not in buf:
                    buf += self._recv(sock, deadline, where)
            except OSError as exc:
                raise YarpConnectionError(f"{where} dropped the connection: {exc}") from exc
        text = buf.decode("utf-8", errors="replace")
        text = text.split("*** end of message")[0]
        return [ln.strip() for ln in text.splitlines() if ln.strip()]

    @staticmethod
    def _recv(sock, deadline: float, where: str) -> bytes:
        left = deadline - time.monotonic()
        if left <= 0:
            raise YarpConnectionError(f"{where} stopped answering (timeout)")
        sock.settimeout(left)
        try:
            chunk = sock.recv(4096)
        except TimeoutError as exc:
            raise YarpConnectionError(f"{where} stopped answering (timeout)") from exc
        if not chunk:
            raise YarpConnectionError(f"{where} closed the connection before replying")
        return chunk

    def query(self, name: str) -> Contact:
        """Where port ``name`` lives; :class:`PortNotFoundError` when it is not registered."""
        if not name.startswith("/"):
            raise PortNotFoundError(f"YARP port names start with '/', got {name!r}")
        for line in self.request(f"query {name}"):
            m = _REG.search(line)
            if m:
                reg, host, port, carrier = m.groups()
                if port.isdigit() and host != "none" and carrier != "none":
                    return Contact(name=reg, host=host, port=int(port), carrier=carrier)
        raise PortNotFoundError(
            f"port {name} is not registered with the name server at {self.host}:{self.port} "
            "(is the robot, the simulator or the device running? `yarp name list` shows them)"
        )

    def version(self) -> str | None:
        """The server's YARP version string (e.g. ``"3.5.0"``), or ``None`` when it won't say."""
        try:
            lines = self.request("version")
        except YarpProtocolError:
            return None
        for line in lines:
            m = re.search(r"version\s+\"?(\d+\.\d+[\w.+-]*)", line)
            if m:
                return m.group(1)
        return None

    def list(self) -> list[Contact]:
        """Every registered port."""
        out = []
        for line in self.request("list"):
            m = _REG.search(line)
            if m and m.group(3).isdigit():
                out.append(Contact(m.group(1), m.group(2), int(m.group(3)), m.group(4)))
        return out


def major_version(version: str | None, *, default: int = 3) -> int:
    """The major number of a version string; ``default`` (3: iCub installations) if unknown."""
    if not version:
        return default
    m = re.match(r"(\d+)", version)
    return int(m.group(1)) if m else default
