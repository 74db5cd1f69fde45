"""The ``thetad`` command handlers, one module per job: run, studies, logs, hil."""
