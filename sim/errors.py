"""The exception tree of ``sim``: catch :class:`SimError` for all of them."""

from __future__ import annotations


class SimError(Exception):
    """Root of every error raised by ``sim``."""


class SequenceError(SimError):
    """A replay sequence is missing, malformed or inconsistent."""


class EmulatorError(SimError):
    """The autopilot emulator could not start or lost its peer."""


class SimConfigError(SimError):
    """A simulator option (synthetic flight, camera, closed loop, replay) is out of range."""
