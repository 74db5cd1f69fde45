"""Reading logs back: inspect, re-stream, re-execute and compare (see the replay issue)."""

from fsw.portable_kernels import pin_portable_kernels

pin_portable_kernels()     # before numpy loads: same bits on every x86-64 machine
