"""What every room shares, below them all: the one InputError, atomic writes, the sequence and EXR
formats, the BMFR dataset layout and the conventions the denoisers and the metrics must agree on."""
