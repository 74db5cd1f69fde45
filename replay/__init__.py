"""Reading logs back: inspect, re-stream, re-execute and compare (see the replay issue)."""

import fsw  # noqa: F401,E402  first: its import pins the numeric kernels before numpy loads
