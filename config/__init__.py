"""Scenario configuration: TOML files, their keys, and how a run is assembled from them."""

import fsw  # noqa: F401,E402  first: its import pins the numeric kernels before numpy loads
