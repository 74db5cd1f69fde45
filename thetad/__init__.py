"""``python -m thetad``: the ``thetad`` command line (:mod:`sim.app.main`)."""

from fsw.portable_kernels import pin_portable_kernels

pin_portable_kernels()     # before numpy loads: same bits on every x86-64 machine
