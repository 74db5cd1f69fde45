"""``python -m telemetry.log_process``: the log-writer process (:func:`telemetry.log_writer.serve`),
started by :class:`telemetry.log_writer.ProcessLog`; it reads its work from standard input."""

import sys

from telemetry.log_writer import serve

if __name__ == "__main__":
    sys.exit(serve())
