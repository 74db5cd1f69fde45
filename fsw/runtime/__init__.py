"""The flight process itself: the BLAS thread pin, the portable numeric kernels and the frozen
heap (what is set once per process, before any cycle)."""
