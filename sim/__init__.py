"""Truth models and the harness that runs flight software against them."""

from fsw.portable_kernels import pin_portable_kernels

pin_portable_kernels()     # before numpy loads: same bits on every x86-64 machine
