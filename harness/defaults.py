"""What `run` does when nothing is named: one home, light enough for the CLI's --help to import."""

DEFAULT_DENOISERS = ("noisy", "accumulate", "bmfr", "svgf", "gf")
DEFAULT_RATIO = ("bmfr", "svgf")  # the device-time ratio the reports quote, when both ran
EXAMPLE_PARAM = "bmfr.block_size=16"  # the examples --help and the error lines show
EXAMPLE_AXIS = "bmfr.block_size=16,32,64"
DEFAULT_BLOCK_GRID = "bmfr"  # methods without blocks have their blockiness measured on this method's grid
CACHE_HELP = ("sequence cache (default: $DENOISEBENCH_CACHE, else cache/ in the current folder when running from a "
              "checkout, else the user's cache folder)")  # renderer.api.default_cache_dir
