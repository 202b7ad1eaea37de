"""Link exceptions: port problems keep their errno, firmware refusals keep its code and reason."""

from __future__ import annotations

from host.errors import HostError, UsageError


class LinkError(HostError):
    """Anything that went wrong talking to the firmware."""


class PortError(LinkError):
    """The serial port could not be opened or used; errno is the OS error (ENOENT, EBUSY, EACCES...)."""

    def __init__(self, message: str, errno: int | None = None) -> None:
        super().__init__(message)
        self.errno = errno


class NoAnswerError(LinkError):
    """The firmware did not answer within the bounded number of retransmissions."""


class VersionMismatchError(LinkError):
    """Host and firmware speak different protocol versions."""


class ProtocolError(LinkError):
    """A reply that makes no sense for the request (firmware restarted, wrong program on the port)."""


class RejectedError(LinkError):
    """The firmware refused the request; code is a LINK_E_* value, reason the firmware's own words."""

    def __init__(self, message: str, code: int, reason: str) -> None:
        super().__init__(message)
        self.code = code
        self.reason = reason


class TrajectoryError(UsageError):
    """The CSV is not a trajectory this robot can fly (exit status 2, nothing sent)."""


class IntegrityError(LinkError):
    """The firmware's stored trajectory does not match what was sent."""
