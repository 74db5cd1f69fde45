"""Flight models of the built-in scenarios (SDC factorizations)."""
