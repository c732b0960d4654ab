"""Writing frames to a video: the options (`check_video_options`), frame timing
(`frame_times`) and `VideoRecorder` (.mp4, H.264 yuv420p, or .gif), written to a hidden
partial file and moved into place when complete."""

from __future__ import annotations

import contextlib
import math
import os
from pathlib import Path

import numpy as np

from mjpid.errors import ConfigError
from mjpid.files import writing

VIDEO_FORMATS = (".mp4", ".gif")
#: GIF frame delays are whole 1/100 s and players stretch delays under 20 ms.
GIF_MAX_FPS = 50.0
MIN_SIZE = 16  # px


def check_video_options(path: str | Path, width: int, height: int, fps: float) -> Path:
    """Check an output path and frame size and rate; ConfigError (one line) if they do not fit.

    width, height: pixels (even for .mp4: H.264 with yuv420p halves the colour planes).
    fps: frames per second, > 0 (at most GIF_MAX_FPS for .gif).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_FORMATS:
        got = f"'{path.suffix}'" if path.suffix else "no extension"
        raise ConfigError(f"--out must end in .mp4 or .gif, got {got} ({path})")
    if width < MIN_SIZE or height < MIN_SIZE:
        raise ConfigError(
            f"frame size must be at least {MIN_SIZE}x{MIN_SIZE}, got {width}x{height}"
        )
    if suffix == ".mp4" and (width % 2 or height % 2):
        raise ConfigError(
            f"--width and --height must be even for .mp4 (H.264, yuv420p), got {width}x{height}"
        )
    if not (math.isfinite(fps) and fps > 0):
        raise ConfigError(f"--fps must be positive, got {fps:g}")
    if suffix == ".gif" and fps > GIF_MAX_FPS:
        raise ConfigError(
            f"--fps must be at most {GIF_MAX_FPS:g} for .gif (frame delays are whole 1/100 s), got {fps:g}"
        )
    return path


def check_rollout_options(
    path: str | Path, *, seconds: float, fps: float, width: int, height: int, speed: float = 1.0
) -> Path:
    """`check_video_options` plus the episode length: seconds > 0 and at least one frame."""
    if not (math.isfinite(seconds) and seconds > 0):
        raise ConfigError(f"--seconds must be positive, got {seconds:g}")
    path = check_video_options(path, width, height, fps)
    if not (math.isfinite(speed) and speed > 0):
        raise ConfigError(f"--speed must be positive, got {speed:g}")
    if round(seconds * fps / speed) < 1:
        raise ConfigError(
            f"{seconds:g} s at {fps:g} fps and speed {speed:g} is less than one frame"
        )
    return path


def check_frame_count(seconds: float, fps: float, speed: float, timestep: float) -> int:
    """The number of frames, or ConfigError (one line) when there would be more frames
    than physics steps (each frame would repeat an interpolated pose, at great cost).

    seconds: simulated time, s; timestep: the model's physics step, s.
    """
    frames = round(seconds * fps / speed)
    steps = round(seconds / timestep)
    if frames > steps:
        raise ConfigError(
            f"{frames} frames from {steps} physics steps ({seconds:g} s at {timestep:g} s per "
            f"step): at most one frame per physics step, i.e. --fps <= {speed / timestep:g} "
            f"at --speed {speed:g}"
        )
    return frames


def partial_path(path: str | Path, pid: int) -> Path:
    """Where process `pid` writes the video `path` before it is complete (hidden, same folder)."""
    path = Path(path)
    return path.with_name(f".{path.stem}.{pid}.partial{path.suffix.lower()}")


def frame_times(seconds: float, fps: float, speed: float = 1.0) -> np.ndarray:
    """Simulated time of each frame, s: k speed / fps for k = 0 .. round(seconds fps / speed) - 1.

    speed > 1 is a time-lapse: the video plays `speed` simulated seconds per second.
    """
    return np.arange(round(seconds * fps / speed)) * speed / fps


class VideoRecorder:
    """Writes RGB frames to an .mp4 (H.264, yuv420p) or a .gif, played at `fps` frames/s.

    Frames are (height, width, 3) uint8 arrays, added one by one with `add`. The video
    appears at `path` only when `close()` succeeds (it is written next to it under a
    temporary name first); as a context manager an exception discards it. GIF frames are
    held in memory until close() and their delays are rounded to 1/100 s.
    """

    def __init__(self, path: str | Path, fps: float, width: int, height: int):
        self.path = check_video_options(path, width, height, fps)
        self.fps, self.width, self.height = float(fps), int(width), int(height)
        self.frames = 0
        """Frames added so far."""
        self._tmp = partial_path(self.path, os.getpid())
        self._gif: list[np.ndarray] | None = None
        self._mp4 = None
        with writing(self.path):
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if self.path.suffix.lower() == ".gif":
                self._gif = []
            else:
                import imageio.v2 as imageio

                self._mp4 = imageio.get_writer(
                    self._tmp,
                    format="FFMPEG",
                    mode="I",
                    fps=self.fps,
                    codec="libx264",
                    pixelformat="yuv420p",
                    quality=6,  # libx264 CRF 20
                    macro_block_size=1,  # sizes are checked to be even; never rescale
                    ffmpeg_log_level="error",
                )

    def add(self, frame: np.ndarray) -> None:
        """Append one (height, width, 3) uint8 frame."""
        frame = np.asarray(frame)
        if frame.shape != (self.height, self.width, 3) or frame.dtype != np.uint8:
            raise ValueError(
                f"frame must be ({self.height}, {self.width}, 3) uint8, got {frame.shape} {frame.dtype}"
            )
        if self._gif is not None:
            self._gif.append(frame.copy())
        else:
            with writing(self.path):
                self._mp4.append_data(frame)
        self.frames += 1

    def close(self) -> Path:
        """Finish the file and move it to `path`; returns `path` (`OutputError` if it cannot)."""
        try:
            with writing(self.path):
                if self._gif is not None:
                    import imageio.v3 as iio

                    iio.imwrite(
                        self._tmp,
                        np.stack(self._gif),
                        extension=".gif",
                        duration=1000.0 / self.fps,  # ms per frame
                        loop=0,
                    )
                    self._gif = None
                elif self._mp4 is not None:
                    self._mp4.close()
                    self._mp4 = None
                os.replace(self._tmp, self.path)
        except BaseException:
            self.discard()
            raise
        return self.path

    def discard(self) -> None:
        """Stop writing and delete the partial file."""
        if self._mp4 is not None:
            with contextlib.suppress(Exception):  # already failing: keep the first error
                self._mp4.close()
            self._mp4 = None
        self._gif = None
        self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> VideoRecorder:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.discard()
