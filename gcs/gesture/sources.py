"""Frame sources behind one interface: camera index, video file, folder of images.

Every source yields `Frame`s (BGR uint8 image + timestamp in microseconds + index + name).
Camera and video both go through `CaptureSource` (one `cv2.VideoCapture` code path), so a
recorded video runs exactly the code a live camera runs; only the timestamp differs: a camera
stamps frames with the injected clock at grab time (the edge), a file stamps them from its
frame rate (`index / fps`), so replays are deterministic. An image folder plays its sorted
images at a fixed rate. Bad input (no such camera, unreadable file, empty frame) raises
`SourceError` with a message that says what to fix.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


class SourceError(RuntimeError):
    """A frame source cannot be opened or delivered an unusable frame."""


@dataclass(frozen=True, slots=True)
class Frame:
    """One image from a source. `time_us` is the source's timestamp (see module doc)."""

    index: int
    time_us: int
    image_bgr: np.ndarray
    name: str


class FrameSource(Protocol):
    """What the gesture pipeline reads frames from."""

    description: str

    def frames(self) -> Iterator[Frame]:
        """Frames in order until the source ends (a camera never ends by itself)."""
        ...

    def close(self) -> None:
        """Release the device or file."""
        ...


def _check_image(image: object, where: str) -> np.ndarray:
    if image is None:
        raise SourceError(f"{where}: no image (unreadable or unsupported format)")
    arr = np.asarray(image)
    if arr.size == 0 or arr.ndim < 2:
        raise SourceError(f"{where}: empty frame")
    if arr.ndim == 2:
        arr = cv2.cvtColor(arr, cv2.COLOR_GRAY2BGR)
    elif arr.shape[2] == 4:
        arr = cv2.cvtColor(arr, cv2.COLOR_BGRA2BGR)
    if arr.dtype != np.uint8:
        raise SourceError(f"{where}: expected 8-bit image, got {arr.dtype}")
    return arr


class CaptureSource:
    """Frames from `cv2.VideoCapture`: a camera index or a video file (same code for both)."""

    def __init__(
        self,
        capture: cv2.VideoCapture,
        description: str,
        *,
        live: bool,
        clock_us: Callable[[], int] | None = None,
        fps_hint: float = 30.0,
    ) -> None:
        self._capture = capture
        self.description = description
        self.live = live
        self._clock_us = clock_us or (lambda: time.monotonic_ns() // 1000)
        fps = float(capture.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = fps if 1.0 <= fps <= 1000.0 else fps_hint

    @classmethod
    def camera(
        cls,
        index: int,
        *,
        width: int = 640,
        height: int = 480,
        clock_us: Callable[[], int] | None = None,
    ) -> CaptureSource:
        """Open camera `index` (0 = first webcam) at the requested resolution."""
        if not isinstance(index, int) or index < 0:
            raise SourceError(f"camera index must be a non-negative integer, got {index!r}")
        capture = cv2.VideoCapture(index)
        if not capture.isOpened():
            capture.release()
            raise SourceError(
                f"cannot open camera {index}: no such device or it is busy "
                "(try another --camera index, or --video FILE / --images DIR)"
            )
        capture.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        capture.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        return cls(capture, f"camera {index}", live=True, clock_us=clock_us)

    @classmethod
    def video(cls, path: str | Path) -> CaptureSource:
        """Open a video file; frames are stamped index / fps (deterministic replay)."""
        p = Path(path)
        if not p.is_file():
            raise SourceError(f"video file {p} does not exist")
        capture = cv2.VideoCapture(str(p))
        if not capture.isOpened():
            capture.release()
            raise SourceError(f"cannot decode video {p} (unsupported or corrupt file)")
        return cls(capture, f"video {p}", live=False)

    def frames(self) -> Iterator[Frame]:
        """Read until the stream ends; a live camera that stops delivering is an error."""
        index = 0
        while True:
            ok, image = self._capture.read()
            if not ok:
                if self.live:
                    raise SourceError(f"{self.description} stopped delivering frames")
                if index == 0:
                    raise SourceError(f"{self.description} holds no readable frames")
                return
            where = f"{self.description} frame {index}"
            stamp = self._clock_us() if self.live else round(index * 1e6 / self.fps)
            yield Frame(index, int(stamp), _check_image(image, where), where)
            index += 1

    def close(self) -> None:
        """Release the capture device or file."""
        self._capture.release()


class ImageFolderSource:
    """Sorted images of a folder, played at `fps` (timestamps index / fps)."""

    def __init__(self, folder: str | Path, *, fps: float = 30.0) -> None:
        root = Path(folder)
        if not root.is_dir():
            raise SourceError(f"image folder {root} does not exist")
        if not fps > 0:
            raise SourceError(f"fps must be positive, got {fps}")
        self.paths = sorted(p for p in root.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.paths:
            raise SourceError(f"image folder {root} holds no images ({', '.join(IMAGE_SUFFIXES)})")
        self.fps = float(fps)
        self.description = f"images {root}"

    def frames(self) -> Iterator[Frame]:
        """Decode and yield each image; an unreadable one raises SourceError naming it."""
        for index, path in enumerate(self.paths):
            image = _check_image(cv2.imread(str(path), cv2.IMREAD_COLOR), str(path))
            yield Frame(index, round(index * 1e6 / self.fps), image, str(path))

    def close(self) -> None:
        """Nothing to release."""


def open_source(
    *, camera: int | None = None, video: str | Path | None = None, images: str | Path | None = None
) -> FrameSource:
    """Exactly one of camera index, video file or image folder -> its source."""
    given = [x is not None for x in (camera, video, images)]
    if sum(given) != 1:
        raise SourceError("give exactly one of --camera N, --video FILE, --images DIR")
    if camera is not None:
        return CaptureSource.camera(camera)
    if video is not None:
        return CaptureSource.video(video)
    return ImageFolderSource(images)  # type: ignore[arg-type]
