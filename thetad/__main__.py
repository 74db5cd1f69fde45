"""``python -m thetad …`` runs the ``thetad`` command line."""

import sys

from sim.app.main import main

sys.exit(main())
