"""The top-view inset of a video frame: the working plane seen from above, in a corner."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from PIL import Image, ImageDraw

from deltaftc.viz import style
from deltaftc.viz.video.text import TextLayer

if TYPE_CHECKING:
    from deltaftc.viz.video.viewstate import ViewState


class TopViewInset:
    """A top view of the working plane in the bottom-right corner: obstacles, desired path, the
    trail up to the current step and the current (orange) and desired (white ring) positions,
    oriented like the 3D camera (its horizontal right is the inset's right).  Drawn with PIL at
    2x and reduced (anti-aliasing): colour on black plus a coverage mask, so that the reduced
    colour is premultiplied; the path and obstacles once, the trail incrementally."""

    SS = 2  # supersampling
    BOX_ALPHA = 0.45  # the translucent dark box behind the drawing

    def __init__(self, view: ViewState, text: TextLayer):
        self._Image, self._Draw = Image, ImageDraw
        self.v = v = view
        self.label = text
        s, r = v.s, v.r
        self.w, self.h = max(48, round(0.3 * s.width)) // 2 * 2, max(36, round(0.3 * s.height)) // 2 * 2
        _, right, *_ = v.stage.proj
        rh = np.asarray(right[:2], float)
        rh = rh / np.linalg.norm(rh) if np.linalg.norm(rh) > 0.1 else np.array([1.0, 0.0])
        self.R = np.array([rh, [-rh[1], rh[0]]])  # rows: inset right, inset up (away from the camera)
        pts = [r["p_d"][:, :2]]
        for sh in v.shapes:
            if sh[0] == "circle":
                pts.append(sh[1] + sh[2] * np.array([[1, 1], [-1, -1], [1, -1], [-1, 1]]))
            else:
                pts.append(sh[1])
        uv = np.vstack(pts) @ self.R.T
        lo, hi = uv.min(axis=0), uv.max(axis=0)
        self.title_h = text.regular.h + 2
        pad = 6 * v.px
        span = np.maximum(hi - lo, 1e-3)
        self.scale = min((self.w - 2 * pad) / span[0], (self.h - 2 * pad - self.title_h) / span[1])
        self.c_uv = (lo + hi) / 2
        self.c_px = np.array([self.w / 2, self.title_h + (self.h - self.title_h) / 2])
        S = self.SS
        self.lw_path = max(S, round(1.5 * v.px * S))  # at least 1 px, and 1.5 px for the trail
        self.lw_trail = max(round(1.5 * S), round(2.0 * v.px * S))
        self.trail_rgb = style.rgb255(style.TRAIL)
        size = (self.w * S, self.h * S)
        self.base = (Image.new("RGB", size, 0), Image.new("L", size, 0))
        d = self._draws(self.base)
        ob = style.rgb255(style.OBSTACLE)
        for sh in v.shapes:
            if sh[0] == "circle":
                (cx, cy), rad = self.px_of(sh[1])[0], sh[2] * self.scale * S
                self._both(d, "ellipse", (cx - rad, cy - rad, cx + rad, cy + rad), fill=ob)
            else:
                self._both(d, "polygon", [tuple(q) for q in self.px_of(sh[1])], fill=ob)
        path = [tuple(q) for q in self.px_of(r["p_d"][v.path_idx, :2])]
        self._both(d, "line", path, fill=style.rgb255(style.PATH), width=self.lw_path)
        self.img = tuple(x.copy() for x in self.base)
        self.done = 0

    def _draws(self, imgs):
        return tuple(self._Draw.Draw(x) for x in imgs)

    @staticmethod
    def _both(draws, op: str, xy, **kw) -> None:
        """The same primitive in colour and (255) in the coverage mask."""
        c, m = draws
        getattr(c, op)(xy, **kw)
        getattr(m, op)(xy, **{k: (255 if k in ("fill", "outline") else x) for k, x in kw.items()})

    def px_of(self, xy: np.ndarray) -> np.ndarray:
        """Supersampled inset pixel coordinates (x right, y down) of world (x, y) points."""
        uv = np.atleast_2d(xy) @ self.R.T - self.c_uv
        return (self.c_px + np.c_[uv[:, 0], -uv[:, 1]] * self.scale) * self.SS

    def draw(self, frame: np.ndarray, k: int, margin: int) -> None:
        v, r = self.v, self.v.r
        p, idx = r["p"], v.trail_idx
        nfix = max(0, int(np.searchsorted(idx, k, side="right")) - 1)
        if nfix < self.done:
            self.img, self.done = tuple(x.copy() for x in self.base), 0
        if nfix > self.done:
            q = [tuple(x) for x in self.px_of(p[idx[self.done : nfix + 1], :2])]
            self._both(self._draws(self.img), "line", q, fill=self.trail_rgb, width=self.lw_trail, joint="curve")
            self.done = nfix
        img = tuple(x.copy() for x in self.img)
        d = self._draws(img)
        if idx[nfix] != k:
            ab = [tuple(x) for x in self.px_of(p[[idx[nfix], k], :2])]
            self._both(d, "line", ab, fill=self.trail_rgb, width=self.lw_trail)
        S = self.SS
        (dx, dy), (px, py) = self.px_of(r["p_d"][k, :2])[0], self.px_of(p[k, :2])[0]
        rr = 3.5 * v.px * S
        self._both(
            d, "ellipse", (dx - rr, dy - rr, dx + rr, dy + rr), outline=(255, 255, 255), width=max(1, round(v.px * S))
        )
        rr = 2.5 * v.px * S
        self._both(d, "ellipse", (px - rr, py - rr, px + rr, py + rr), fill=style.PLATFORM_MARK)
        rgb = np.asarray(img[0].reduce(S), np.float32)  # premultiplied by coverage (black ground)
        a = np.asarray(img[1].reduce(S), np.float32)[..., None] * np.float32(1 / 255)
        fh, fw = frame.shape[:2]
        x0, y0 = fw - margin - self.w, fh - margin - self.h
        if x0 < 0 or y0 < 0:
            return
        reg = frame[y0 : y0 + self.h, x0 : x0 + self.w].astype(np.float32)
        reg *= np.float32(1 - self.BOX_ALPHA)
        reg += np.float32(self.BOX_ALPHA * 15.0)
        reg *= 1 - a
        reg += rgb
        frame[y0 : y0 + self.h, x0 : x0 + self.w] = reg.astype(np.uint8)
        self.label.draw(frame, [("top view", (220, 220, 220), False)], x0, y0, alpha=0.0)
