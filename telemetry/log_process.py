"""``python -m telemetry.log_process``: the log-writer process (:func:`telemetry.log_writer.serve`),
started by :class:`telemetry.log_writer.ProcessLog`; it reads its work from standard input."""

import signal
import sys

if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.SIG_IGN)        # before the imports: Ctrl-C is the loop's
    from telemetry.log_writer import serve

    sys.exit(serve())
