"""Writing frames to MP4 (imageio + imageio-ffmpeg) or GIF (imageio + Pillow), imported lazily.

A missing optional dependency raises ``ImportError`` naming the extra to install:
``pip install 'crowdnav-rgl[video]'`` for MP4, ``pip install 'crowdnav-rgl[render]'`` for GIF.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import Iterable

import numpy as np

from crowdnav_env.atomic import atomic_path
from crowdnav_env.optional import require

__all__ = ["save_video", "require_imageio", "require_ffmpeg", "has_mp4_encoder", "VIDEO_SUFFIXES"]

VIDEO_SUFFIXES = (".mp4", ".gif")
VIDEO_EXTRA = "pip install 'crowdnav-rgl[video]'"
RENDER_EXTRA = "pip install 'crowdnav-rgl[render]'"


def require_imageio():
    return require("imageio.v2", "writing videos", "render")


def require_ffmpeg() -> str:
    """The ffmpeg executable of imageio-ffmpeg, or ImportError naming the ``video`` extra."""
    try:
        import imageio_ffmpeg
    except ImportError as exc:
        raise ImportError(f"writing MP4 needs imageio-ffmpeg: {VIDEO_EXTRA} (or write a .gif instead)") from exc
    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError as exc:  # the package is there but no binary for this platform
        raise ImportError(f"imageio-ffmpeg found no ffmpeg binary ({exc}): {VIDEO_EXTRA} or install ffmpeg") from exc


def has_mp4_encoder() -> bool:
    try:
        require_ffmpeg()
        require_imageio()
    except ImportError:
        return False
    return True


def save_video(frames: Iterable[np.ndarray], path: str | os.PathLike, fps: float = 4.0,
               gif_fallback: bool = False) -> Path:
    """Write RGB frames (H, W, 3) uint8 to ``path`` (.mp4 or .gif) and return the path written.

    MP4 needs imageio-ffmpeg; without it this raises ImportError naming the ``video`` extra,
    or, with ``gif_fallback``, warns and writes ``path`` with the suffix .gif instead. The file
    is written to a temporary name in the same folder and renamed (no half-written videos)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"video path must end in one of {VIDEO_SUFFIXES}, got {path.name!r}")
    frames = [np.ascontiguousarray(f, dtype=np.uint8) for f in frames]
    if not frames:
        raise ValueError("no frames to write")
    shape = frames[0].shape
    if len(shape) != 3 or shape[2] != 3 or any(f.shape != shape for f in frames):
        raise ValueError(f"frames must all be (H, W, 3) uint8 of one shape, got {sorted({f.shape for f in frames})}")
    imageio = require_imageio()
    if suffix == ".mp4":
        try:
            require_ffmpeg()
        except ImportError as exc:
            if not gif_fallback:
                raise
            path, suffix = path.with_suffix(".gif"), ".gif"
            warnings.warn(f"{exc}; writing a GIF instead: {path}", stacklevel=2)
    with atomic_path(path) as tmp:
        if suffix == ".mp4":
            h, w = shape[:2]
            if h % 2 or w % 2:  # yuv420p needs even sizes
                frames = [np.pad(f, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge") for f in frames]
            with imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264", quality=7,
                                    pixelformat="yuv420p", macro_block_size=1, ffmpeg_log_level="error") as writer:
                for f in frames:
                    writer.append_data(f)
        else:
            imageio.mimsave(tmp, frames, format="GIF", duration=1000.0 / fps, loop=0)
    return path
