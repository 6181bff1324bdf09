"""Typed faults of the YARP body. All are :class:`speakerloc.errors.RobotError` subclasses."""

from __future__ import annotations

from ...errors import AudioInputError, RobotError


class YarpError(RobotError):
    """Any failure talking to a YARP network."""


class YarpConnectionError(YarpError, ConnectionError):
    """The name server or a port cannot be reached, or a socket operation timed out."""


class PeerGoneError(YarpConnectionError):
    """The peer closed the connection in the middle of a message or stream."""


class PortNotFoundError(YarpError, LookupError):
    """The name server does not know the port (is the robot or simulator running?)."""


class YarpProtocolError(YarpError):
    """Bytes that do not follow the YARP protocol or the expected message type."""


class YarpRateError(YarpError, AudioInputError):
    """A sound stream at a sample rate or channel count the pipeline cannot take."""


class YarpCommandError(YarpError):
    """The control board refused a command (it answered ``[fail]``)."""


class YarpNoReplyError(YarpProtocolError):
    """An RPC port acknowledged a command but sent no reply: it does not speak the protocol
    the command was written in (e.g. a YARP 3.x vocab Bottle sent to a 4.x thrift board)."""


class ControlBoardProtocolError(YarpProtocolError):
    """No control board answered in either RPC protocol (vocab for YARP 3.x, thrift for 4.x)."""
