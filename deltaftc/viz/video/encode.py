"""H.264 encoding of the videos: an MP4 writer over PyAV and an encoder thread."""

from __future__ import annotations

import queue
import threading
from fractions import Fraction
from pathlib import Path

import numpy as np

from deltaftc.viz.video.settings import VIDEO_CRF, VIDEO_PRESET


class VideoWriter:
    """H.264 (libx264, yuv420p) MP4 writer over PyAV; frames are RGB uint8 (H, W, 3)."""

    def __init__(self, path: Path, width: int, height: int, fps: int, crf: int = VIDEO_CRF, preset: str = VIDEO_PRESET):
        import av

        self.path = Path(path)
        self.container = av.open(str(self.path), mode="w", format="mp4")
        st = self.container.add_stream("libx264", rate=Fraction(int(fps), 1))
        st.width, st.height, st.pix_fmt = int(width), int(height), "yuv420p"
        self.time_base = st.time_base = Fraction(1, int(fps))
        st.options = {"crf": str(int(crf)), "preset": preset}
        self.stream = st
        self.n = 0
        self._av = av

    def write(self, frame: np.ndarray) -> None:
        vf = self._av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")
        vf.pts = self.n
        vf.time_base = self.time_base  # not stream.time_base: the mp4 muxer changes that to 1/15360
        self.n += 1
        for pkt in self.stream.encode(vf):
            self.container.mux(pkt)

    def close(self) -> None:
        for pkt in self.stream.encode():
            self.container.mux(pkt)
        self.container.close()


class EncodeThread:
    """Encodes in a worker thread (x264 and PyAV release the GIL) while the main thread renders;
    a bounded queue keeps memory flat.  Errors resurface in put() / close()."""

    def __init__(self, maxsize: int = 8):
        self.q: queue.Queue = queue.Queue(maxsize=maxsize)
        self.exc: BaseException | None = None
        self.th = threading.Thread(target=self._work, name="deltaftc-encode", daemon=True)
        self.th.start()

    def _work(self) -> None:
        while True:
            item = self.q.get()
            if item is None:
                return
            if self.exc is not None:
                continue
            w, frame = item
            try:
                w.write(frame)
            except BaseException as exc:  # noqa: BLE001 - re-raised in the main thread
                self.exc = exc

    def put(self, writer: VideoWriter, frame: np.ndarray) -> None:
        if self.exc is not None:
            raise self.exc
        self.q.put((writer, frame))

    def close(self) -> None:
        self.q.put(None)
        self.th.join()
        if self.exc is not None:
            raise self.exc
