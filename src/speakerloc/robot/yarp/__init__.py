"""The iCub body over a YARP network, reachable with pip alone.

:class:`YarpRobot` implements :class:`speakerloc.robot.Robot` on top of a :class:`Transport`:
the official ``yarp`` bindings when they import, else a small pure-Python client of the YARP
protocol (:mod:`.nameserver`, :mod:`.carrier`, :mod:`.bottle`, :mod:`.messages`).
"""

from .bottle import TAGS_YARP3, TAGS_YARP4, Float32, Int64, Vocab, decode, encode, tag_table
from .errors import (
    PeerGoneError,
    PortNotFoundError,
    YarpCommandError,
    YarpConnectionError,
    YarpError,
    YarpProtocolError,
    YarpRateError,
)
from .nameserver import Contact, NameServer, find_name_server
from .robot import YarpPorts, YarpRobot, clamp_head, head_move_bottles, stop_bottle
from .transport import (
    BindingsTransport,
    PureTransport,
    StreamItem,
    StreamReader,
    Transport,
    bindings_available,
    make_transport,
)

__all__ = [
    "TAGS_YARP3", "TAGS_YARP4", "Float32", "Int64", "Vocab", "decode", "encode", "tag_table",
    "PeerGoneError", "PortNotFoundError", "YarpCommandError", "YarpConnectionError",
    "YarpError", "YarpProtocolError", "YarpRateError",
    "Contact", "NameServer", "find_name_server",
    "YarpPorts", "YarpRobot", "clamp_head", "head_move_bottles", "stop_bottle",
    "BindingsTransport", "PureTransport", "StreamItem", "StreamReader", "Transport",
    "bindings_available", "make_transport",
]
