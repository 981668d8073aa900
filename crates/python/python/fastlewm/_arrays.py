"""Array conversions between PyTorch tensors, numpy arrays and what the Rust core takes.

The core reads C-contiguous numpy arrays in place; ``as_array`` copies only when the input is
not already such an array of the right dtype (a CPU torch tensor is shared, not copied).
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: ImageNet statistics of LeWM's (and stable-worldmodel's) image transform.
IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], dtype=np.float32)


def is_torch(x: Any) -> bool:
    """Whether ``x`` is a torch tensor (without importing torch)."""
    return type(x).__module__.startswith("torch") and hasattr(x, "detach")


def as_array(x: Any, dtype: Any, what: str) -> np.ndarray:
    """``x`` (numpy array, torch tensor, nested lists) as a C-contiguous array of ``dtype``."""
    if is_torch(x):
        x = x.detach().cpu().numpy()
    a = np.asarray(x)
    if a.dtype == object:
        raise TypeError(f"{what}: expected a numeric array, got {type(x).__name__}")
    if dtype == np.uint8 and a.dtype != np.uint8:
        raise TypeError(f"{what}: expected uint8 frames, got dtype {a.dtype}")
    return np.ascontiguousarray(a, dtype=dtype)


def like(result: np.ndarray, torch_like: bool) -> Any:
    """``result`` as a torch tensor (sharing its memory) when the caller passed torch."""
    if torch_like:
        import torch

        return torch.from_numpy(result)
    return result


def frames_uint8(pixels: Any, size: int, what: str = "pixels") -> np.ndarray:
    """Frames as the encoder takes them, uint8 ``[N, size, size, 3]``.

    Accepts uint8 ``[N, S, S, 3]`` or ``[S, S, 3]`` (our envs, stable-worldmodel's raw
    observations), uint8 channels-first ``[N, 3, S, S]``, or stable-worldmodel's float layout
    ``[N, 3, S, S]`` normalised with ImageNet's mean and std (LeWM's transform), which is
    mapped back to uint8 by rounding: exact for frames that came from uint8 without resizing.
    Frames of another size are refused: the core does not resize.
    """
    if is_torch(pixels):
        pixels = pixels.detach().cpu().numpy()
    a = np.asarray(pixels)
    if a.dtype == object or not (a.dtype == np.uint8 or np.issubdtype(a.dtype, np.floating)):
        raise TypeError(f"{what}: expected uint8 or float frames, got dtype {a.dtype}")
    if a.ndim == 3:
        a = a[None]
    if a.ndim != 4:
        raise ValueError(f"{what} of shape {a.shape}: expected frames [N, {size}, {size}, 3] or [N, 3, {size}, {size}]")
    channels_first = a.shape[1] == 3 and a.shape[-1] != 3
    if np.issubdtype(a.dtype, np.floating):
        if not channels_first:
            raise ValueError(
                f"{what} of shape {a.shape}: float frames must be stable-worldmodel's [N, 3, S, S], ImageNet-normalised"
            )
        rgb = a.transpose(0, 2, 3, 1) * IMAGENET_STD + IMAGENET_MEAN
        if not np.isfinite(rgb).all():
            raise ValueError(f"{what}: float frames hold NaN or infinite values")
        a = np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8)
    elif channels_first:
        a = a.transpose(0, 2, 3, 1)
    if a.shape[1:] != (size, size, 3):
        raise ValueError(
            f"{what} of shape {a.shape} (as [N, H, W, 3]): the model encodes {size} x {size} frames and does not resize"
        )
    return np.ascontiguousarray(a)


def current_frames(pixels: Any) -> np.ndarray:
    """One frame per env from stable-worldmodel's layouts: ``(B, S, T, ...)`` after a solver's
    expansion (every sample holds the env's frames: the first), ``(B, T, ...)`` with a history
    of ``T`` frames (the last, the current one), or ``(B, ...)``."""
    if is_torch(pixels):
        pixels = pixels.detach().cpu().numpy()
    p = np.asarray(pixels)
    if p.ndim == 6:
        return p[:, 0, -1]
    if p.ndim == 5:
        return p[:, -1]
    return p
