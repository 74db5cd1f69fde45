"""Truth simulators: they integrate the real dynamics between flight cycles."""
