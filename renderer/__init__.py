"""Renders sequences with Mitsuba 3 and owns the on-disk sequence format (docs/FORMAT.md)."""
