"""Exceptions of ems_dp. Every message names the file, field or row that was wrong."""


class EmsDpError(ValueError):
    """Bad input (config, map, drive, request): the message says what and where."""


class ConfigError(EmsDpError):
    """A configuration file has a missing, mistyped or out-of-range field."""


class DriveError(EmsDpError):
    """A drive (route) file or array is malformed."""


class InfeasibleError(EmsDpError):
    """The requested plan cannot be met (e.g. final-SOC target unreachable)."""

    def __init__(self, message, reachable=None):
        super().__init__(message)
        #: (soc_low, soc_high) reachable at the end of the horizon, if known
        self.reachable = reachable


class CacheError(EmsDpError):
    """A table cache file is corrupt, truncated or built for another configuration."""
