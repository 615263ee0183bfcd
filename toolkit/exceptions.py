"""Exception hierarchy of pinmpc. Every error raised on bad input derives from PinmpcError."""

from __future__ import annotations

__all__ = ["BridgeError", "DimensionError", "InvalidURDFError", "ParameterError", "PinmpcError", "RobotLoadError",
           "UnknownRobotError"]


class PinmpcError(Exception):
    """Base class of every error pinmpc raises on purpose."""


class RobotLoadError(PinmpcError):
    """A robot description could not be found, read or accepted."""


class UnknownRobotError(RobotLoadError):
    """A robot name is neither bundled nor shipped by example-robot-data."""


class InvalidURDFError(RobotLoadError):
    """A URDF file exists but is malformed or physically unusable."""


class DimensionError(PinmpcError, ValueError):
    """An array has the wrong shape, or holds NaN or infinite values."""


class ParameterError(PinmpcError, ValueError):
    """A parameter is outside its allowed range or of the wrong kind."""


class BridgeError(PinmpcError):
    """The compiled CasADi-Pinocchio bridge is missing or failed to generate a function."""
