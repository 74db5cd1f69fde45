"""Flight software: what would fly.

Control laws (θ-D and the FSDRE baseline), gain-table design and loading, and the flight-software
step that turns a sensor frame into an actuator command. Nothing here imports ``sim``: the flight
code never sees the truth.
"""

__version__ = "0.1.0"
