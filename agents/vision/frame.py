"""The frame contract of the vision functions: what they accept, and the error otherwise.

A frame is a numpy array ``(H, W, 3)`` or ``(H, W, 4)`` of dtype uint8 (BGR or BGRA, as
OpenCV delivers it), H, W >= 1; a band is ``(H, W)`` uint8. Anything else is a
``FrameError`` (a ``ValueError``) whose message says what was wrong. Legal but empty of
content (all black, saturated, 1x1) is not an error: each algorithm returns its defined
"nothing found" result.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

U8 = npt.NDArray[np.uint8]


class FrameError(ValueError):
    """An input that is not a frame (or band) the vision functions can process."""


def check_frame(frame: object, name: str = "frame") -> U8:
    """Return ``frame`` if it is a (H, W, 3|4) uint8 array, else raise ``FrameError``."""
    if not isinstance(frame, np.ndarray):
        raise FrameError(f"{name} must be a numpy array, got {type(frame).__name__}")
    if frame.dtype != np.uint8:
        raise FrameError(f"{name} must be uint8, got {frame.dtype}")
    if frame.ndim != 3 or frame.shape[2] not in (3, 4):
        raise FrameError(f"{name} must be (H, W, 3|4) colour, got shape {frame.shape}")
    if frame.shape[0] == 0 or frame.shape[1] == 0:
        raise FrameError(f"{name} is empty: shape {frame.shape}")
    return frame


def check_band(band: object, name: str = "band") -> U8:
    """Return ``band`` if it is a non-empty (H, W) uint8 array, else raise ``FrameError``."""
    if not isinstance(band, np.ndarray):
        raise FrameError(f"{name} must be a numpy array, got {type(band).__name__}")
    if band.dtype != np.uint8:
        raise FrameError(f"{name} must be uint8, got {band.dtype}")
    if band.ndim != 2 or band.size == 0:
        raise FrameError(f"{name} must be a non-empty (H, W) array, got shape {band.shape}")
    return band
