"""The error the package's configuration checks raise, and what every executable does about a
crash it cannot catch."""

from __future__ import annotations

import faulthandler
import io


class ConfigError(ValueError):
    """A configuration file or value is missing, malformed or out of range."""


def enable_faulthandler() -> None:
    """A crash in native code (rclpy, Fast DDS, numba) leaves its Python stack on stderr. Where
    stderr is no file (a test's captured stream) there is nowhere to write it: nothing to do."""
    try:
        faulthandler.enable()
    except (AttributeError, ValueError, io.UnsupportedOperation):
        pass
