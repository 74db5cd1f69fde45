"""``python -m thetad``: the ``thetad`` command line (:mod:`sim.app.main`)."""
