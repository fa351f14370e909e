"""What `run` does when nothing is named: one home, light enough for the CLI's --help to import."""

DEFAULT_DENOISERS = ("noisy", "accumulate", "bmfr", "svgf", "gf")
DEFAULT_RATIO = ("bmfr", "svgf")  # the device-time ratio the reports quote, when both ran
