"""The flight executive and its parts: the rate-group scheduler, the mode logic, the cycle
budget, the decision rules, the flight-software step, the compiled tick, the cycle records and
the flight segment."""
