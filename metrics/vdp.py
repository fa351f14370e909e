"""ColorVideoVDP (cvvdp) of a whole sequence on linear HDR frames (optional extra [vdp]).

ColorVideoVDP (Mantiuk et al., "ColorVideoVDP: A visual difference predictor for image,
video and display distortions", ACM TOG 43(4), SIGGRAPH 2024) predicts the visible
difference between a test and a reference video in JOD (just-objectionable-difference)
units: 10 means no visible difference. It runs on PyTorch, on the CPU here.

Display model (docs/METRICS.md, "ColorVideoVDP"): cvvdp's built-in `standard_hdr_linear`
(30-inch 3840x2160 HDR monitor, 1500 cd/m² peak, 10⁶:1 contrast, 10 lux ambient,
viewed from 0.7472 m, BT.709 primaries, linear input), with the scene-linear value 1.0
shown at 203 cd/m², the HDR reference white of ITU-R BT.2408. Frames are shown at the
display's own pixel pitch. The frame rate is the camera path's (manifest camera_path.fps).

Frames are read one at a time from callables, so a sequence is never held in memory.
"""
from __future__ import annotations

import importlib.util
import time
from typing import Callable

import numpy as np

from denoisebench.core.errors import InputError

INSTALL_HINT = "pip install 'denoisebench[vdp]' (or: pip install cvvdp)"
DISPLAY = "standard_hdr_linear"
WHITE_NITS = 203.0  # ITU-R BT.2408 HDR reference white: scene-linear 1.0
DEFAULT_FPS = 30.0


def unavailable() -> str | None:
    """Why cvvdp cannot run here, or None. Looked up only: importing PyTorch costs seconds."""
    for mod, pkg in (("torch", "torch"), ("pycvvdp", "cvvdp")):
        if importlib.util.find_spec(mod) is None:
            return f"needs the {pkg} package: {INSTALL_HINT}"
    return None


def describe(fps: float) -> dict:
    return {"metric": "cvvdp", "display": DISPLAY, "white_nits": WHITE_NITS, "fps": fps,
            "text": f"ColorVideoVDP on linear HDR, display {DISPLAY} (1500 cd/m² peak, 10 lux), scene 1.0 = "
                    f"{WHITE_NITS:g} cd/m², {fps:g} fps"}


def cvvdp_sequence(test: Callable[[int], np.ndarray], reference: Callable[[int], np.ndarray], frames: int,
                   width: int, height: int, fps: float = DEFAULT_FPS) -> dict:
    """JOD of the test frames against the reference frames: {"jod", "seconds", "frames", "display"}.

    test(i), reference(i): frame i as (H, W, 3) linear RGB.
    """
    why = unavailable()
    if why is not None:
        raise InputError(f"cvvdp: {why}")
    if frames < 1:
        raise InputError("cvvdp: no frames")
    import pycvvdp
    import torch
    from pycvvdp.video_source import video_source_dm

    t0 = time.perf_counter()
    photometry = pycvvdp.vvdp_display_photo_eotf(1500, contrast=1000000, source_colorspace="BT.709-linear",
                                                 E_ambient=10, exposure=WHITE_NITS)

    def tensor(img, what, i):
        a = np.asarray(img, dtype=np.float32)
        if a.shape != (height, width, 3):
            raise InputError(f"cvvdp: {what} frame {i} has shape {a.shape}, expected {(height, width, 3)}")
        a = np.nan_to_num(a, nan=0.0, posinf=0.0, neginf=0.0).clip(0.0, None)
        return torch.from_numpy(np.ascontiguousarray(a.transpose(2, 0, 1)))[None, :, None]  # B C F H W

    class Source(video_source_dm):
        def get_video_size(self):
            return (height, width, frames)

        def get_frames_per_second(self):
            return float(fps)

        def get_test_frame(self, i, device, colorspace):
            return self.apply_dm_and_color_transform(tensor(test(i), "test", i).to(device), colorspace)

        def get_reference_frame(self, i, device, colorspace):
            return self.apply_dm_and_color_transform(tensor(reference(i), "reference", i).to(device), colorspace)

    metric = pycvvdp.cvvdp(display_name=DISPLAY, display_photometry=photometry, quiet=True,
                           device=torch.device("cpu"))
    with torch.no_grad():
        jod, _ = metric.predict_video_source(Source(display_photometry=photometry))
    return {"jod": float(jod), "seconds": round(time.perf_counter() - t0, 3), "frames": frames,
            "display": describe(fps)}
