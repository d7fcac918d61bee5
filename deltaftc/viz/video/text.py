"""Text of the video overlay: a glyph atlas (PIL + matplotlib's DejaVu Sans Mono, rasterised
once per size) composed with numpy, so the per-frame cost is a few small array copies."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from deltaftc.memo import Memo, memo

EXTRA_GLYPHS = "\u25a0\u25a1\u2014\u00d7"  # black and white squares, em dash, multiplication sign


class Font:
    def __init__(self, px: int, bold: bool = False):
        name = "DejaVuSansMono-Bold.ttf" if bold else "DejaVuSansMono.ttf"
        try:
            import matplotlib

            font = ImageFont.truetype(str(Path(matplotlib.get_data_path()) / "fonts" / "ttf" / name), px)
        except Exception:  # noqa: BLE001 - PIL's own font
            font = ImageFont.load_default(px)
        self.adv = max(1, int(round(font.getlength("M"))))
        asc, desc = font.getmetrics()
        self.h = asc + desc
        self.glyphs: dict[str, np.ndarray] = {}
        for c in [*map(chr, range(32, 127)), *EXTRA_GLYPHS]:
            img = Image.new("L", (self.adv, self.h), 0)
            ImageDraw.Draw(img).text((0, 0), c, font=font, fill=255)
            self.glyphs[c] = np.asarray(img)
        self._blank = self.glyphs[" "]

    def mask(self, text: str) -> np.ndarray:
        """Coverage (h, adv * len(text)) uint8 of a one-line ASCII string."""
        g = self.glyphs
        return np.hstack([g.get(c, self._blank) for c in text]) if text else self._blank[:, :0]


@memo(maxsize=16)
def _font(px: int, bold: bool) -> Font:
    return Font(px, bold)


class TextLayer:
    """Text boxes blended into frames: translucent dark box, coloured lines."""

    def __init__(self, height: int, scale: float = 1.0):
        px = max(9, round(height / 30 * scale))
        self.regular, self.bold = _font(px, False), _font(px, True)
        self.pad = max(2, px // 3)
        self.gap = max(1, px // 6)
        self._layers: Memo[tuple[int, int, np.ndarray, np.ndarray]] = Memo(maxsize=64)

    def draw(
        self,
        frame: np.ndarray,
        lines: Sequence[tuple[str, tuple[int, int, int], bool]],
        x: int,
        y: int,
        alpha: float = 0.6,
    ) -> None:
        """Lines (text, rgb, bold) in a box with its top-left corner at (x, y); negative x / y
        count from the right / bottom edge."""
        W, H, A, AC = self._layer(tuple(lines))
        fh, fw = frame.shape[:2]
        x = fw - W + x + 1 if x < 0 else x
        y = fh - H + y + 1 if y < 0 else y
        x0, y0, x1, y1 = max(x, 0), max(y, 0), min(x + W, fw), min(y + H, fh)
        if x1 <= x0 or y1 <= y0:
            return
        sl = slice(y0 - y, y1 - y), slice(x0 - x, x1 - x)
        reg = frame[y0:y1, x0:x1].astype(np.float32)
        if alpha:
            reg *= np.float32(1.0 - alpha)
            reg += np.float32(alpha * 15.0)
        reg *= A[sl]
        reg += AC[sl]
        frame[y0:y1, x0:x1] = reg.astype(np.uint8)

    def size(self, lines: Sequence[tuple[str, tuple[int, int, int], bool]]) -> tuple[int, int]:
        """(width, height) in pixels of the box that draw() makes of these lines."""
        return self._layer(tuple(lines))[:2]

    def _layer(self, lines: tuple[tuple[str, tuple[int, int, int], bool], ...]):
        """(W, H, 1 - coverage (H, W, 1), coverage * colour (H, W, 3)) of a text box, float32;
        cached, so a static box (legend, controller name) costs two array operations a frame."""
        return self._layers.get_or_make(lines, lambda: self._make_layer(lines))

    def _make_layer(self, lines: tuple[tuple[str, tuple[int, int, int], bool], ...]):
        """`_layer`'s box, made anew."""
        masks = [((self.bold if b else self.regular).mask(t), rgb) for t, rgb, b in lines]
        lh = self.regular.h + self.gap
        W = max(m.shape[1] for m, _ in masks) + 2 * self.pad
        H = len(masks) * lh - self.gap + 2 * self.pad
        A = np.zeros((H, W, 1), np.float32)
        AC = np.zeros((H, W, 3), np.float32)
        for i, (m, rgb) in enumerate(masks):
            ty, tx = self.pad + i * lh, self.pad
            a = m[:, :, None].astype(np.float32) * np.float32(1 / 255)
            A[ty : ty + m.shape[0], tx : tx + m.shape[1]] = a
            AC[ty : ty + m.shape[0], tx : tx + m.shape[1]] = a * np.asarray(rgb, np.float32)
        A = 1.0 - A
        return W, H, A, AC
