"""Writing frames: PNG files and MP4 videos (imageio with the ffmpeg binary of imageio-ffmpeg)."""
from __future__ import annotations

from pathlib import Path
from typing import Optional, Tuple

import numpy as np

# --------------------------------------------------------------------------
# output
# --------------------------------------------------------------------------

def as_rgb_uint8(frame) -> np.ndarray:
    a = np.asarray(frame)
    if a.ndim == 2:
        a = np.repeat(a[:, :, None], 3, axis=2)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ValueError(f"frame must be (H, W, 3) or (H, W, 4), got {a.shape}")
    a = a[:, :, :3]
    if a.dtype != np.uint8:
        if np.issubdtype(a.dtype, np.floating) and np.nanmax(a) <= 1.0:
            a = a * 255.0
        a = np.clip(np.nan_to_num(a), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(a)


def save_png(frame, path) -> Path:
    """Write an (H, W, 3) uint8 frame as PNG (parent folders are created)."""
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(as_rgb_uint8(frame)).save(path, format="PNG")
    return path


def load_png(path) -> np.ndarray:
    """Read a PNG back as (H, W, 3) uint8."""
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"), dtype=np.uint8).copy()


class VideoWriter:
    """MP4 (H.264, yuv420p) writer on top of imageio-ffmpeg.

    Frames are padded (edge-replicated) to even width/height, as yuv420p
    requires; all frames must have the same size.  Usable as a context
    manager; ``close()`` may be called more than once.
    """

    def __init__(self, path, fps: float = 30.0, quality: Optional[float] = 8, codec: str = "libx264"):
        self.path = Path(path)
        self.fps = float(fps)
        if not self.fps > 0:
            raise ValueError("fps must be > 0")
        self.quality = quality
        self.codec = codec
        self.n_frames = 0
        self._writer = None
        self._shape: Optional[Tuple[int, int]] = None
        self._closed = False

    def append(self, frame) -> None:
        if self._closed:
            raise RuntimeError(f"VideoWriter for {self.path} is closed")
        a = as_rgb_uint8(frame)
        h, w = a.shape[:2]
        if h % 2 or w % 2:
            a = np.pad(a, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        if self._writer is None:
            import imageio.v2 as iio

            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = iio.get_writer(
                str(self.path), format="FFMPEG", mode="I", fps=self.fps, codec=self.codec,
                pixelformat="yuv420p", quality=self.quality, macro_block_size=1,
                ffmpeg_log_level="error",
            )
            self._shape = a.shape[:2]
        elif a.shape[:2] != self._shape:
            raise ValueError(f"frame size {a.shape[1]}x{a.shape[0]} differs from the first "
                             f"frame's {self._shape[1]}x{self._shape[0]}")
        self._writer.append_data(a)
        self.n_frames += 1

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self._writer is not None:
            w, self._writer = self._writer, None
            w.close()

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass
