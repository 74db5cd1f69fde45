"""``python -m thetad``: the ``thetad`` command line (:mod:`sim.app.main`)."""

import fsw  # noqa: F401,E402  first: its import pins the numeric kernels before numpy loads
