"""Exceptions raised by the flight software for bad input, each naming the bad value."""


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or shape, or out of range.

    The message names the value, where it came from (file and key) and what was expected; the
    command line prints it on one line and exits with code 2.
    """


class DesignError(ConfigError):
    """Offline gain-table design cannot proceed (unstabilizable pair, non-finite Riccati solution,
    a singular Lyapunov operator under the ``error`` policy)."""


class GainTableError(ValueError):
    """A gain-table file is unreadable, incomplete, or its content hash does not match."""


class PlantError(ConfigError):
    """A user plant's method failed (raised, or wrote into its read-only argument): the message
    names the plant, the method and the state, with the plant's own words."""
