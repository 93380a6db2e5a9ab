"""The policy's view of a camera frame: small, square, grayscale, area-averaged.

The driver node publishes it on ``image`` and the learning code builds the same view from logged
full-size frames, so both must use this one function. Pure numpy (no OpenCV), so the learning side
needs no camera extra.
"""

from __future__ import annotations

import numpy as np

# ITU-R BT.601 luma weights, as OpenCV's RGB2GRAY.
_LUMA = np.array([0.299, 0.587, 0.114], dtype=np.float32)


def grayscale(image: np.ndarray) -> np.ndarray:
    """Luma of an HxWx3 rgb8 image as float32 in [0, 255]; an HxW image is returned as float32."""
    if image.ndim == 2:
        return image.astype(np.float32)
    if image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected HxW or HxWx3, got shape {image.shape}")
    return image.astype(np.float32) @ _LUMA


def _area_weights(n_in: int, n_out: int) -> np.ndarray:
    """An (n_out, n_in) matrix whose rows average the input cells each output cell covers."""
    edges = np.linspace(0.0, n_in, n_out + 1)
    cells = np.arange(n_in)
    lo = np.maximum(edges[:-1, None], cells[None, :])
    hi = np.minimum(edges[1:, None], cells[None, :] + 1)
    overlap = np.clip(hi - lo, 0.0, None)
    return (overlap / overlap.sum(axis=1, keepdims=True)).astype(np.float32)


def policy_view(image: np.ndarray, size: int) -> np.ndarray:
    """A ``size`` x ``size`` mono8 view of an rgb8 or mono8 image: grayscale, then area-averaged.

    Each output pixel is the mean of the input area it covers (fractional edges weighted), like
    OpenCV's ``INTER_AREA``; the aspect ratio is not kept, as the policy sees the whole frame.
    Divide by 255 for the [0, 1] input the encoders take.
    """
    if size <= 0:
        raise ValueError(f"size must be > 0, got {size}")
    gray = grayscale(np.asarray(image))
    h, w = gray.shape
    rows = _area_weights(h, size)
    cols = _area_weights(w, size)
    view = rows @ gray @ cols.T
    return np.clip(np.rint(view), 0, 255).astype(np.uint8)
