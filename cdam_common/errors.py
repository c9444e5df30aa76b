"""The error the package's configuration checks raise."""

from __future__ import annotations


class ConfigError(ValueError):
    """A configuration file or value is missing, malformed or out of range."""
