"""Truth models and the harness that runs flight software against them."""

import fsw  # noqa: F401,E402  first: its import pins the numeric kernels before numpy loads
