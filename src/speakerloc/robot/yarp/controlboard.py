"""The two control-board RPC protocols of YARP, and which one a board speaks.

A head control board is driven over its RPC port in one of two protocols:

``vocab`` (YARP 3.x: ``controlboardwrapper2`` and the 3.x ``controlBoard_nws_yarp``, port
``<prefix>/head/rpc:i``)
    Bottles of vocabs, from ``RPCMessagesParser.cpp`` and ``ControlBoardVocabs.h``
    (robotology/yarp 3.5 and 3.12): ``[get] [axes]`` is answered
    ``[is] [axes] n [tsta] count time [ok]`` (the stamp flat, as ``appendTimeStamp`` adds it;
    captured from real 3.5.1 and 3.12.3 boards), ``[get] [encs]`` with
    ``[is] [encs] (angles...) [tsta] count time [ok]``; reference speeds
    ``[set] [velg] n (joints) (speeds)``, moves ``[set] [posg] n (joints) (angles)``, stops
    ``[set] [stog] n (joints)``, control mode ``[set] [icmd] [cmod] j [pos]``; a refusal is
    ``[fail]`` alone.
``thrift`` (YARP 4.x ``controlBoard_nws_yarp``, port ``<prefix>/head/nws/rpc:i``)
    The ``ControlBoardMsgs`` service of ``src/devices/messages/ControlBoardMsgs/
    ControlBoardMsgs.thrift`` (4.0.0), as ``yarpidl_thrift`` serialises it
    (``t_yarp_generator.cc``, ``idl/WireWriter.cpp``): a command is a Bottle of the method
    name (a string: ``WireWriter::writeTag`` sends words longer than 4 characters as strings)
    then its arguments (``list<i32>`` and ``list<double>`` as lists); a method returning a
    ``yReturnValue`` answers the ``ReturnValue`` alone, written by ``ReturnValue::write``
    (``libYARP_dev/.../ReturnValue.cpp``) as the list ``([ok])`` (or ``[err1]``..``[err7]``,
    ``[miss]``); a method returning a struct answers a list of its flattened fields, e.g.
    ``getAxesRPC`` -> ``(([ok]) 6)``, ``getEncoderAllRPC`` -> ``(([ok]) (angles...))``.
    Control modes are the int32 values of ``SelectableControlModeEnum`` (``IControlMode.h``:
    ``VOCAB_CM_POSITION = createVocab32('p','o','s')``).

A 4.0 board given a vocab Bottle only acknowledges it (no reply); the transports turn that
into :class:`~.errors.YarpNoReplyError`, and :func:`detect_board` tries the other protocol.
The probe (``getAxes``) carries no floating-point value either way, so it reads the same
whatever Bottle float tags the peer uses.
"""

from __future__ import annotations

import inspect
import logging
from collections.abc import Sequence

import numpy as np

from .bottle import Vocab, to_text, vocab32
from .errors import (
    ControlBoardProtocolError,
    PortNotFoundError,
    YarpCommandError,
    YarpConnectionError,
    YarpError,
    YarpNoReplyError,
    YarpProtocolError,
)

log = logging.getLogger("speakerloc.yarp")

PROTOCOLS = ("vocab", "thrift")
#: ``ReturnValue::return_code`` (``ReturnValue.h``, 4.0.0): what each failure code means.
RETURN_CODES = {
    "ok": "ok",
    "err1": "generic error",
    "err2": "not implemented by the device",
    "err3": "nws/nwc communication error",
    "err4": "deprecated method",
    "err5": "method failed (invalid state or request)",
    "err6": "device not ready",
    "err7": "input out of bounds",
    "miss": "uninitialised return value",
}
VOCAB_CM_POSITION = vocab32("pos")


class ControlBoard:
    """One head control board reached through ``transport`` at RPC port ``port``.

    Parameters
    ----------
    transport : Transport
        How RPC Bottles travel (:class:`~.transport.PureTransport` or the bindings).
    port : str
        The board's RPC port.
    local : str
        Our name for the connection.
    """

    protocol = "?"
    #: YARP major version whose library writes this protocol (sets the Bottle float tags).
    library_major = 0

    def __init__(self, transport, port: str, *, local: str):
        self.transport, self.port, self.local = transport, port, local
        self.n_axes: int | None = None
        #: Every command sent (Python Bottles), newest last, for logs and tests.
        self.sent: list[list] = []

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.port!r}, axes={self.n_axes})"

    def describe(self) -> str:
        return f"{self.protocol} RPC on {self.port} ({self.n_axes} axes)"

    def call(self, bottle: list) -> list:
        """Send one command Bottle and return the reply (raises on no reply / timeout)."""
        self.sent.append(bottle)
        del self.sent[:-256]
        if _takes_assume_version(self.transport):
            return self.transport.rpc(self.port, bottle, local=self.local,
                                      assume_version=self.library_major)
        return self.transport.rpc(self.port, bottle, local=self.local)

    # the interface YarpRobot uses; every method raises YarpCommandError on a refusal
    def axes(self) -> int:
        raise NotImplementedError

    def encoders(self) -> np.ndarray:
        raise NotImplementedError

    def set_ref_speeds(self, joints: Sequence[int], speeds: Sequence[float]) -> None:
        raise NotImplementedError

    def position_move(self, joints: Sequence[int], refs: Sequence[float]) -> None:
        raise NotImplementedError

    def stop(self, joints: Sequence[int]) -> None:
        raise NotImplementedError

    def set_position_mode(self, joints: Sequence[int]) -> None:
        raise NotImplementedError

    def halt(self, joints: Sequence[int]) -> str:
        """Stop ``joints``; if the board refuses the stop, hold them where the encoders say
        they are (a position move to the measured angles). Returns ``"stop"`` or ``"hold"``.

        YARP 3.5's ``fakeMotionControl`` refuses every stop (its per-joint ``stopRaw`` returns
        false; seen on a real 3.5.1 peer) while it takes position moves: without the fallback a
        client could not even open on it. A board that refuses both raises the stop's
        :class:`~.errors.YarpCommandError`.
        """
        joints = [int(j) for j in joints]
        try:
            self.stop(joints)
            return "stop"
        except YarpCommandError as exc:
            try:
                enc = self.encoders()
                self.position_move(joints, [float(enc[j]) for j in joints])
            except (YarpError, IndexError) as exc2:
                raise exc from exc2
            if not getattr(self, "_warned_hold", False):
                self._warned_hold = True
                log.warning("%s; holding joints %s at their encoder angles instead", exc, joints)
            return "hold"


def _takes_assume_version(transport) -> bool:
    # Transports written before the 4.x support have rpc(port, bottle, *, local)
    try:
        params = inspect.signature(transport.rpc).parameters
    except (TypeError, ValueError):  # pragma: no cover - builtins
        return False
    return "assume_version" in params or any(
        p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())


# ---------------------------------------------------------------------------------------------
# YARP 3.x vocab RPC


def _is_vocab(v, word: str) -> bool:
    return isinstance(v, Vocab) and str(v) == word


class VocabBoard(ControlBoard):
    """The YARP 3.x vocab protocol (``RPCMessagesParser``)."""

    protocol = "vocab"
    library_major = 3

    def _set(self, bottle: list) -> None:
        reply = self.call(bottle)
        if not reply or _is_vocab(reply[0], "fail") or not _is_vocab(reply[-1], "ok"):
            raise YarpCommandError(
                f"control board {self.port} refused {to_text(bottle)}: {to_text(reply)}")

    def _get(self, what: str, reply: list | None = None) -> object:
        bottle = [Vocab("get"), Vocab(what)]
        if reply is None:
            reply = self.call(bottle)
        if (len(reply) >= 3 and _is_vocab(reply[0], "is") and _is_vocab(reply[1], what)
                and not _is_vocab(reply[-1], "fail")):
            return reply[2]
        if reply and _is_vocab(reply[0], "fail"):
            raise YarpCommandError(f"control board {self.port} refused {to_text(bottle)}")
        raise YarpProtocolError(
            f"{self.port} answered {to_text(bottle)} with {to_text(reply)[:120]!r}, not "
            f"'[is] [{what}] ...': not a YARP 3.x vocab control board")

    def axes(self) -> int | None:
        reply = self.call([Vocab("get"), Vocab("axes")])
        if len(reply) == 1 and _is_vocab(reply[0], "ok"):
            # a minimal board that acknowledges every vocab command with [ok]: it takes vocab
            # Bottles, but does not say how many joints it has
            log.warning("control board %s answers [get] [axes] with [ok] alone: vocab RPC, "
                        "joint count unknown", self.port)
            self.n_axes = None
            return None
        n = self._get("axes", reply)
        if isinstance(n, bool) or not isinstance(n, int) or n <= 0:
            raise YarpProtocolError(f"{self.port}: [get] [axes] gave {n!r}, not a joint count")
        self.n_axes = n
        return n

    def encoders(self) -> np.ndarray:
        v = self._get("encs")
        if not isinstance(v, list):
            raise YarpProtocolError(f"{self.port}: [get] [encs] gave {v!r}, not a list")
        return np.asarray([float(x) for x in v], np.float64)

    def set_ref_speeds(self, joints, speeds) -> None:
        self._set([Vocab("set"), Vocab("velg"), len(joints), [int(j) for j in joints],
                   [float(s) for s in speeds]])

    def position_move(self, joints, refs) -> None:
        self._set([Vocab("set"), Vocab("posg"), len(joints), [int(j) for j in joints],
                   [float(r) for r in refs]])

    def stop(self, joints) -> None:
        self._set([Vocab("set"), Vocab("stog"), len(joints), [int(j) for j in joints]])

    def set_position_mode(self, joints) -> None:
        for j in joints:
            self._set([Vocab("set"), Vocab("icmd"), Vocab("cmod"), int(j), Vocab("pos")])


# ---------------------------------------------------------------------------------------------
# YARP 4.x thrift ControlBoardMsgs


def _return_code(v) -> str | None:
    """The code of a serialised ``ReturnValue`` (``([ok])``), else ``None``."""
    if isinstance(v, list) and len(v) == 1 and isinstance(v[0], Vocab):
        return str(v[0])
    return None


class ThriftBoard(ControlBoard):
    """The YARP 4.x ``ControlBoardMsgs`` thrift service of ``controlBoard_nws_yarp``."""

    protocol = "thrift"
    library_major = 4

    def _check(self, bottle: list, code: str | None, reply: list) -> None:
        if code is None:
            raise YarpProtocolError(
                f"{self.port} answered {to_text(bottle)[:60]} with {to_text(reply)[:120]!r}: "
                "not a ControlBoardMsgs ReturnValue (is this a YARP 4.x controlBoard_nws_yarp?)")
        if code != "ok":
            raise YarpCommandError(
                f"control board {self.port} refused {to_text(bottle)}: [{code}] "
                f"({RETURN_CODES.get(code, 'unknown code')})")

    def _void(self, bottle: list) -> None:
        reply = self.call(bottle)
        self._check(bottle, _return_code(reply), reply)

    def _struct(self, bottle: list, n_fields: int) -> list:
        reply = self.call(bottle)
        code = _return_code(reply[0]) if len(reply) == n_fields else None
        if code is None and _return_code(reply) not in (None, "ok"):
            code = _return_code(reply)  # a bare failure code
        self._check(bottle, code, reply)
        return reply[1:]

    def axes(self) -> int:
        (n,) = self._struct(["getAxesRPC"], 2)
        if isinstance(n, bool) or not isinstance(n, int) or n <= 0:
            raise YarpProtocolError(f"{self.port}: getAxesRPC gave {n!r}, not a joint count")
        self.n_axes = n
        return n

    def encoders(self) -> np.ndarray:
        (v,) = self._struct(["getEncoderAllRPC"], 2)
        if not isinstance(v, list):
            raise YarpProtocolError(f"{self.port}: getEncoderAllRPC gave {v!r}, not a list")
        return np.asarray([float(x) for x in v], np.float64)

    def set_ref_speeds(self, joints, speeds) -> None:
        self._void(["setTrajSpeedGroupRPC", [int(j) for j in joints], [float(s) for s in speeds]])

    def position_move(self, joints, refs) -> None:
        self._void(["positionMoveGroupRPC", [int(j) for j in joints], [float(r) for r in refs]])

    def stop(self, joints) -> None:
        self._void(["stopGroupRPC", [int(j) for j in joints]])

    def set_position_mode(self, joints) -> None:
        self._void(["setControlModeGroupRPC", [int(j) for j in joints],
                    [VOCAB_CM_POSITION] * len(joints)])


BOARDS = {"vocab": VocabBoard, "thrift": ThriftBoard}


def rpc_port_candidates(prefix: str, part: str = "head") -> list[str]:
    """The RPC ports a head board may have, most recent convention first."""
    return [f"{prefix}/{part}/nws/rpc:i", f"{prefix}/{part}/rpc:i"]


def detect_board(transport, ports: Sequence[str], *, local: str,
                 protocol: str | None = None) -> ControlBoard:
    """Find which of ``ports`` is a control board and which protocol it answers.

    Each registered port is asked for its number of axes, in the protocol its name suggests
    first (``.../nws/rpc:i`` is the 4.x thrift port, ``.../rpc:i`` the 3.x vocab one) and then
    in the other one, unless ``protocol`` forces one. Nothing is assumed: the board's own
    answer decides.

    Raises
    ------
    PortNotFoundError
        None of ``ports`` is registered.
    ControlBoardProtocolError
        Ports exist but none answered either protocol (each attempt is listed).
    """
    if protocol is not None and protocol not in PROTOCOLS:
        raise ControlBoardProtocolError(f"protocol must be one of {PROTOCOLS}, got {protocol!r}")
    present = [p for p in ports if transport.exists(p)]
    if not present:
        raise PortNotFoundError(
            "no control-board RPC port: none of " + ", ".join(ports) + " is registered (is the "
            "robot/simulator running? name the port with --rpc-port)")
    def natural(port: str) -> str:
        return "thrift" if port.endswith("/nws/rpc:i") else "vocab"

    other = {"thrift": "vocab", "vocab": "thrift"}
    if protocol:
        attempts = [(port, protocol) for port in present]
    else:
        # each port in the protocol its name suggests (3.x rpc:i first: a peer with both
        # names is more likely a 3.x board plus a remapper), then the other protocol
        first = sorted(present, key=lambda q: natural(q) == "thrift")
        attempts = [(q, natural(q)) for q in first] + [(q, other[natural(q)]) for q in first]
    tried = []
    for port, name in attempts:
        board = BOARDS[name](transport, port, local=local)
        try:
            board.axes()
        except (YarpNoReplyError, YarpCommandError, YarpProtocolError,
                YarpConnectionError) as exc:
            tried.append(f"{port} as {name}: {exc}")
            log.info("control board %s does not answer %s RPC: %s", port, name, exc)
            transport.forget(port)
            continue
        log.info("control board %s speaks %s RPC (%s axes)", port, name, board.n_axes)
        return board
    raise ControlBoardProtocolError(
        "no control board answered: " + "; ".join(tried) + ". A YARP 3.x board speaks vocab "
        "RPC on <prefix>/head/rpc:i, a 4.x board thrift ControlBoardMsgs on "
        "<prefix>/head/nws/rpc:i")


__all__ = ["BOARDS", "PROTOCOLS", "ControlBoard", "ThriftBoard", "VocabBoard", "YarpError",
           "detect_board", "rpc_port_candidates"]
