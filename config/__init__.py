"""Scenario configuration: TOML files, their keys, and how a run is assembled from them."""

from fsw.portable_kernels import pin_portable_kernels

pin_portable_kernels()     # before numpy loads: same bits on every x86-64 machine
