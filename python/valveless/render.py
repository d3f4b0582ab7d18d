"""``render_mode="rgb_array"`` frames, drawn with numpy alone (no pygame or matplotlib).

Left: the vertical cylinder with its load — rod position within the stroke, cap-side chamber A
(below the piston) and rod-side chamber B (above it) coloured by their pressure, a green mark at
the reference position — and two pressure bars with the charge (blue) and relief (red) levels.
Right: the pressure plane p_a–p_b of thesis Fig. 4.12 (axes from 0 to 0.6·P_relief, ticks every
1 MPa) with the diagonal p_a = p_b (where the shuttle valve switches), the charge-pressure lines,
the recent trajectory (older points lighter) and the current state.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

HEIGHT, WIDTH = 400, 720

BACKGROUND = (245, 245, 240)
INK = (40, 40, 40)
STEEL = (120, 125, 135)
LOAD = (90, 90, 95)
CHARGE = (40, 90, 220)
RELIEF = (210, 40, 40)
REFERENCE = (20, 160, 60)
DIAGONAL = (160, 160, 160)
TRAIL = (200, 60, 30)

# Cylinder geometry [px].
_BARREL_X = (60, 140)
_BARREL_BOTTOM = 380
_PISTON_H = 10
_STROKE_PX = 160
_ROD_X = (92, 108)
_ROD_LENGTH = 175
_BARS_X = ((190, 215), (235, 260))
_BARS_Y = (40, 380)
#: Upper end of the pressure-plane axes as a fraction of the relief pressure (the load pressures
#: of the thesis experiments stay well below relief; points beyond are drawn at the edge).
PLANE_RANGE = 0.6
# Pressure plane [px].
_PLANE_X0, _PLANE_Y0, _PLANE_SIZE = 340, 25, 340

# 3×5 glyphs for the few labels.
_GLYPHS = {
    "A": ["010", "101", "111", "101", "101"],
    "B": ["110", "101", "110", "101", "110"],
    "P": ["110", "101", "110", "100", "100"],
    "X": ["101", "101", "010", "101", "101"],
    "=": ["000", "111", "000", "111", "000"],
    " ": ["000", "000", "000", "000", "000"],
}


def pressure_color(p: float, relief: float) -> tuple[int, int, int]:
    """Blue at 0 Pa through white-ish to red at the relief pressure."""
    t = float(np.clip(p / relief, 0.0, 1.0))
    low, mid, high = np.array(CHARGE), np.array((235, 225, 200)), np.array(RELIEF)
    c = low + (mid - low) * (t / 0.5) if t < 0.5 else mid + (high - mid) * ((t - 0.5) / 0.5)
    return tuple(int(v) for v in c)


def _rect(img: np.ndarray, x0: int, y0: int, x1: int, y1: int, color) -> None:
    h, w, _ = img.shape
    x0, x1 = sorted((max(0, min(w, x0)), max(0, min(w, x1))))
    y0, y1 = sorted((max(0, min(h, y0)), max(0, min(h, y1))))
    img[y0:y1, x0:x1] = color


def _frame(img: np.ndarray, x0: int, y0: int, x1: int, y1: int, color, t: int = 2) -> None:
    _rect(img, x0, y0, x1, y0 + t, color)
    _rect(img, x0, y1 - t, x1, y1, color)
    _rect(img, x0, y0, x0 + t, y1, color)
    _rect(img, x1 - t, y0, x1, y1, color)


def _polyline(img: np.ndarray, xs, ys, colors, thickness: int = 1) -> None:
    """Segments between consecutive points; ``colors`` is one color or one per segment."""
    xs, ys = np.asarray(xs, float), np.asarray(ys, float)
    if len(xs) < 2:
        return
    colors = np.asarray(colors, np.uint8)
    if colors.ndim == 1:
        colors = np.broadcast_to(colors, (len(xs) - 1, 3))
    h, w, _ = img.shape
    for k in range(len(xs) - 1):
        n = int(max(abs(xs[k + 1] - xs[k]), abs(ys[k + 1] - ys[k]))) + 2
        px = np.rint(np.linspace(xs[k], xs[k + 1], n)).astype(int)
        py = np.rint(np.linspace(ys[k], ys[k + 1], n)).astype(int)
        for d in range(-(thickness // 2), thickness - thickness // 2):
            qx, qy = px + d, py
            ok = (qx >= 0) & (qx < w) & (qy >= 0) & (qy < h)
            img[qy[ok], qx[ok]] = colors[k]
            qx, qy = px, py + d
            ok = (qx >= 0) & (qx < w) & (qy >= 0) & (qy < h)
            img[qy[ok], qx[ok]] = colors[k]


def _disk(img: np.ndarray, cx: float, cy: float, r: float, color) -> None:
    h, w, _ = img.shape
    y, x = np.ogrid[:h, :w]
    img[(x - cx) ** 2 + (y - cy) ** 2 <= r * r] = color


def _text(img: np.ndarray, x: int, y: int, text: str, color, scale: int = 2) -> None:
    for i, ch in enumerate(text.upper()):
        glyph = _GLYPHS.get(ch)
        if glyph is None:
            continue
        for row, bits in enumerate(glyph):
            for col, bit in enumerate(bits):
                if bit == "1":
                    gx = x + (i * 4 + col) * scale
                    gy = y + row * scale
                    _rect(img, gx, gy, gx + scale, gy + scale, color)


def _cylinder(img, position_m, reference_m, p_a, p_b, stroke_m, relief) -> None:
    frac = float(np.clip(position_m / stroke_m, -0.05, 1.05))
    top = _BARREL_BOTTOM - _PISTON_H - _STROKE_PX
    piston_y = _BARREL_BOTTOM - _PISTON_H - frac * _STROKE_PX
    x0, x1 = _BARREL_X
    # Chamber B above the piston, chamber A below.
    _rect(img, x0, top, x1, int(piston_y), pressure_color(p_b, relief))
    _rect(img, x0, int(piston_y) + _PISTON_H, x1, _BARREL_BOTTOM, pressure_color(p_a, relief))
    _rect(img, x0, int(piston_y), x1, int(piston_y) + _PISTON_H, STEEL)
    _frame(img, x0 - 3, top - 3, x1 + 3, _BARREL_BOTTOM + 3, INK, t=3)
    rod_top = int(piston_y) - _ROD_LENGTH
    _rect(img, _ROD_X[0], rod_top, _ROD_X[1], int(piston_y), STEEL)
    _rect(img, x0 - 10, rod_top - 24, x1 + 10, rod_top, LOAD)
    ref = _BARREL_BOTTOM - _PISTON_H - float(np.clip(reference_m / stroke_m, 0, 1)) * _STROKE_PX
    _rect(img, x1 + 4, int(ref) - 1, x1 + 22, int(ref) + 2, REFERENCE)
    _text(img, x0 + 8, _BARREL_BOTTOM - 16, "A", INK)
    _text(img, x0 + 8, top + 4, "B", INK)


def _bars(img, p_a, p_b, charge, relief) -> None:
    y_top, y_bottom = _BARS_Y
    full = 1.1 * relief

    def level(p: float) -> float:
        return y_bottom - float(np.clip(p / full, 0, 1)) * (y_bottom - y_top)

    for (x0, x1), p, label in zip(_BARS_X, (p_a, p_b), ("A", "B"), strict=True):
        _frame(img, x0 - 2, y_top - 2, x1 + 2, y_bottom + 2, INK)
        _rect(img, x0, int(level(p)), x1, y_bottom, pressure_color(p, relief))
        _text(img, x0 + 4, y_bottom + 6, "P" + label, INK)
    for p, color in ((charge, CHARGE), (relief, RELIEF)):
        y = int(level(p))
        _rect(img, _BARS_X[0][0] - 6, y - 1, _BARS_X[1][1] + 6, y + 1, color)


def _plane(img, p_a, p_b, trail, charge, relief) -> None:
    x0, y0, size = _PLANE_X0, _PLANE_Y0, _PLANE_SIZE
    lo, hi = -0.03 * relief, PLANE_RANGE * relief

    def to_px(pa, pb):
        pa, pb = np.asarray(pa, float), np.asarray(pb, float)
        u = np.clip((pa - lo) / (hi - lo), 0, 1)
        v = np.clip((pb - lo) / (hi - lo), 0, 1)
        return x0 + u * size, y0 + (1 - v) * size

    _rect(img, x0, y0, x0 + size, y0 + size, (255, 255, 255))
    xs, ys = to_px([lo, hi], [lo, hi])
    _polyline(img, xs, ys, DIAGONAL, thickness=2)
    for p, color in ((charge, CHARGE), (relief, RELIEF)):
        if lo < p < hi:
            xs, ys = to_px([p, p], [lo, hi])
            _polyline(img, xs, ys, color)
            xs, ys = to_px([lo, hi], [p, p])
            _polyline(img, xs, ys, color)
    for tick in np.arange(0.0, hi, 1e6):  # every 1 MPa
        tx, ty = to_px(tick, tick)
        _rect(img, int(tx), y0 + size - 6, int(tx) + 1, y0 + size, INK)
        _rect(img, x0, int(ty), x0 + 6, int(ty) + 1, INK)
    if len(trail) > 1:
        pts = np.asarray(trail, float)
        xs, ys = to_px(pts[:, 0], pts[:, 1])
        age = np.linspace(0.85, 0.0, len(pts) - 1)[:, None]
        colors = (np.array(TRAIL) * (1 - age) + 255 * age).astype(np.uint8)
        _polyline(img, xs, ys, colors, thickness=2)
    cx, cy = to_px(p_a, p_b)
    _disk(img, float(cx), float(cy), 5, INK)
    _frame(img, x0 - 2, y0 - 2, x0 + size + 2, y0 + size + 2, INK)
    _text(img, x0 + size - 30, y0 + size + 8, "PA", INK)
    _text(img, x0 - 30, y0 + 4, "PB", INK)


def draw_frame(
    *,
    position_m: float,
    reference_m: float,
    pressure_a_pa: float,
    pressure_b_pa: float,
    stroke_m: float,
    charge_pressure_pa: float,
    relief_pressure_pa: float,
    trail: Sequence[tuple[float, float]] = (),
) -> np.ndarray:
    """One ``HEIGHT × WIDTH × 3`` uint8 frame of the state (SI inputs, gauge pressures)."""
    img = np.empty((HEIGHT, WIDTH, 3), np.uint8)
    img[:] = BACKGROUND
    _cylinder(img, position_m, reference_m, pressure_a_pa, pressure_b_pa, stroke_m, relief_pressure_pa)
    _bars(img, pressure_a_pa, pressure_b_pa, charge_pressure_pa, relief_pressure_pa)
    _plane(img, pressure_a_pa, pressure_b_pa, trail, charge_pressure_pa, relief_pressure_pa)
    return img
