"""Image, temporal and timing metrics, defined in docs/METRICS.md."""
