"""The palette shared by the figures, the recording and the videos.

Controllers: a fixed colour for each of the paper's controllers (the same in every figure,
recording and video, whatever the order or the company), and for any other -- a plug-in, a
declared variant, the proposed controller of a ``[claims]`` table -- the next unused fallback
colour, in the order given (distinct from every fixed one, reused only past the last).

Fault states and events, the same meaning everywhere:

    FAULT_ACTIVE       an actuator fault is active and not yet detected (yellow)
    FAULT_DETECTED     the actuator fault is detected (red)
    ACCOMMODATING      the FTC controller compensates it (green)
    SENSOR_ACTIVE      a sensor fault is active and not yet diagnosed (magenta)
    SENSOR_DIAGNOSED   the sensor fault is diagnosed, the reading reconstructed (green)
    NOMINAL, DIVERGED  grey, purple

The fault and scene colours are (r, g, b) in 0..1, as MuJoCo takes them; `rgb255` gives the
0..255 form of rerun and of the video overlay's text.  The figures (white background) draw the
fault onset and the detection as lines of their own (ONSET_LINE, DETECT_LINE): yellow would
not read on white.
"""

from __future__ import annotations

from collections.abc import Sequence

RGB = tuple[int, int, int]

CONTROLLER_COLORS: dict[str, str] = {
    "ftc_hinf": "#1f77b4",  # blue: the paper's proposed FTC
    "hinf": "#ff7f0e",  # orange
    "smc": "#2ca02c",  # green
    "fl": "#9467bd",  # purple
    "hinf_truevel": "#8c564b",  # brown
    # the colours these took as the first fallbacks of the shipped scenarios' lists
    "ftc_smc": "#17becf",  # cyan
    "ftc_fl": "#e377c2",  # pink
    "ftc_hinf_table1": "#bcbd22",  # olive
    "hinf_table1": "#7f7f7f",  # grey
}
FALLBACK_COLORS = ["#393b79", "#843c39", "#637939", "#7b4173", "#e7ba52"]

# fault states and events, (r, g, b) in 0..1
FAULT_ACTIVE = (1.0, 0.9, 0.0)  # yellow: apart from the orange platform
FAULT_DETECTED = (1.0, 0.08, 0.08)
SENSOR_ACTIVE = (1.0, 0.15, 0.85)
SENSOR_DIAGNOSED = (0.2, 0.9, 0.3)
# state lanes only, 0..255
NOMINAL: RGB = (110, 110, 110)
ACCOMMODATING: RGB = (0, 160, 90)
DIVERGED: RGB = (120, 0, 120)
CAMERA_DROPPED: RGB = DIVERGED

# the figures' event lines (matplotlib colours, on white)
ONSET_LINE = "#d62728"
DETECT_LINE = "0.25"
SENSOR_DECISION = "#9467bd"
ACTUATOR_DECISION = "#ff7f0e"

# per-channel colours of multi-channel series (channels 1..3): normal, light (references, true
# values), dark (totals)
CHANNEL: list[RGB] = [(228, 26, 28), (55, 126, 184), (77, 175, 74)]
CHANNEL_LIGHT: list[RGB] = [(251, 154, 153), (166, 206, 227), (178, 223, 138)]
CHANNEL_DARK: list[RGB] = [(130, 10, 12), (20, 55, 110), (25, 95, 25)]

# the scene (videos), (r, g, b[, a]) in 0..1: desired path, end-effector trail, obstacles, platform
PATH = (0.95, 0.95, 0.95, 1.0)
TRAIL = (0.05, 0.85, 1.0, 1.0)
OBSTACLE = (0.62, 0.35, 0.95, 0.45)  # violet, translucent: apart from the fault colours
PLATFORM_MARK: RGB = (240, 140, 25)


def controller_colors(names: Sequence[str]) -> dict[str, str]:
    """Colour (hex) per controller: the fixed CONTROLLER_COLORS where known, else the next free fallback."""
    out: dict[str, str] = {}
    free = [c for c in FALLBACK_COLORS if c not in CONTROLLER_COLORS.values()]
    i = 0
    for n in names:
        if n in CONTROLLER_COLORS:
            out[n] = CONTROLLER_COLORS[n]
        else:
            out[n] = free[i % len(free)]
            i += 1
    return out


def rgb(hex_color: str) -> RGB:
    """'#rrggbb' -> (r, g, b) in 0..255."""
    h = hex_color.lstrip("#")
    return (int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16))


def rgb255(c: Sequence[float]) -> RGB:
    """(r, g, b[, a]) in 0..1 -> (r, g, b) in 0..255 (truncated)."""
    return (int(255 * c[0]), int(255 * c[1]), int(255 * c[2]))
