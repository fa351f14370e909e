"""OpenCL denoisers behind one interface (denoisers.base.Denoiser)."""
