"""Flight software: what would fly.

Control laws (θ-D and the FSDRE baseline), gain-table design and loading, and the flight-software
step that turns a sensor frame into an actuator command. Nothing here imports ``sim``: the flight
code never sees the truth.
"""

from fsw.runtime.portable_kernels import pin_portable_kernels

pin_portable_kernels()     # before numpy loads: same bits on every x86-64 machine

__version__ = "0.1.0"
