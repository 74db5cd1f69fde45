"""Reading logs back: inspect, re-stream, re-execute and compare (see the replay issue)."""
