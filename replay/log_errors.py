"""The log reader's failure, without the reader's imports (the CLI catches it for every
command, and a run that never reads a log back should not load the MCAP reader for it)."""


class LogError(ValueError):
    """The file is not a readable thetad log (not MCAP, or no thetad run metadata)."""
