import sys

from denoisebench.harness.cli import main

# Guarded: spawned worker processes (Dask, multiprocessing) import the main module again.
if __name__ == "__main__":
    sys.exit(main())
