"""The log's failure, without the MCAP writer's imports (the loop's process raises it for a
log-writer process that never loads the SDK here)."""


class LogWriteError(RuntimeError):
    """Writing the log failed mid-run (disk full, file too large, I/O error). The sink closes
    the file without its summary section; everything flushed before reads back (recovery)."""
