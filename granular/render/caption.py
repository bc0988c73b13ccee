"""Text, legend and inset plot, drawn with Pillow onto a rendered frame (host side, no Taichi).

Panels behind text are darkened in NumPy (cheap), text is rasterised with DejaVu Sans from
matplotlib's data folder, and the inset log-log plot of T and R is drawn with ImageDraw
lines (no matplotlib figure per frame).
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, field

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from . import colour
from .settings import RenderSettings

TEXT = (230, 233, 240, 255)
DIM = (160, 166, 180, 255)
T_COLOUR = (255, 170, 60, 255)
R_COLOUR = (90, 200, 255, 255)


@dataclass
class FrameInfo:
    """What the caption says about one frame (physical units)."""

    time: float
    collisions_per_particle: float
    temperature_translational: float
    temperature_rotational: float
    ratio_theory: float
    title: str = ""
    history: list[tuple[float, float, float]] = field(default_factory=list)  # (t, T, R) so far


@functools.lru_cache(maxsize=16)
def font(size: int, bold: bool = False) -> ImageFont.FreeTypeFont:
    import matplotlib

    name = "DejaVuSans-Bold.ttf" if bold else "DejaVuSans.ttf"
    path = os.path.join(matplotlib.get_data_path(), "fonts", "ttf", name)
    try:
        return ImageFont.truetype(path, size)
    except OSError:  # pragma: no cover - matplotlib without its fonts
        return ImageFont.load_default(size)


def _fmt(x: float) -> str:
    if not math.isfinite(x):
        return "\u221e" if x > 0 else "n/a"
    if x == 0:
        return "0"
    if 1e-2 <= abs(x) < 1e4:
        return f"{x:.4g}"
    mant, exp = f"{x:.3e}".split("e")
    return f"{mant}\u00b710^{int(exp)}"


def _darken(arr: np.ndarray, box: tuple[int, int, int, int], factor: float = 0.35) -> None:
    x0, y0, x1, y1 = (max(0, v) for v in box)
    region = arr[y0:y1, x0:x1, :3]
    region[...] = (region * factor).astype(np.uint8)


def caption_lines(info: FrameInfo) -> list[str]:
    T, R = info.temperature_translational, info.temperature_rotational
    ratio = R / T if T > 0 else math.nan
    return [
        f"t = {_fmt(info.time)}     {info.collisions_per_particle:.2f} collisions per particle",
        f"T = {_fmt(T)}     R = {_fmt(R)}",
        f"R/T = {ratio:.4f}     theory {_fmt(info.ratio_theory)}",
    ]


def _legend(draw: ImageDraw.ImageDraw, image: Image.Image, settings: RenderSettings, unit: float) -> None:
    w, h = image.size
    label = colour.LABELS.get(settings.colouring)
    if label is None:
        return
    small = font(max(9, round(13 * unit)))
    pad = round(10 * unit)
    if settings.colouring == "spin_direction":
        size = round(90 * unit)
        x0, y0 = pad, h - pad - size - round(38 * unit)
        wheel = Image.fromarray(colour.colour_wheel(size), "RGBA")
        image.alpha_composite(wheel, (x0, y0))
        draw.text((x0 + size / 2, y0 - 2), "up", font=small, fill=DIM, anchor="md")
        draw.text((x0 + size + 3, y0 + size / 2), "right", font=small, fill=DIM, anchor="lm")
        draw.text((x0, y0 + size + round(6 * unit)), "hue: spin axis on screen (white: along view)",
                  font=small, fill=TEXT)
        draw.text((x0, y0 + size + round(22 * unit)),
                  f"brightness: |\u03c9| / \u03c9_rms up to {settings.resolved_colour_range:g}",
                  font=small, fill=TEXT)
    else:
        length, thick = round(220 * unit), round(14 * unit)
        x0, y0 = pad, h - pad - thick - round(40 * unit)
        bar = colour.colour_bar(settings.resolved_colour_map, length, thick)
        image.paste(Image.fromarray(bar, "RGB"), (x0, y0))
        lo, hi = colour.legend_range(settings)
        for frac in (0.0, 0.5, 1.0):
            x = x0 + frac * (length - 1)
            draw.line([(x, y0 + thick), (x, y0 + thick + 4)], fill=TEXT)
            draw.text((x, y0 + thick + 5), f"{lo + frac * (hi - lo):g}", font=small, fill=TEXT, anchor="ma")
        draw.text((x0, y0 - 4), label, font=small, fill=TEXT, anchor="ld")


def _inset(draw: ImageDraw.ImageDraw, arr_box: tuple[int, int, int, int], history, unit: float) -> None:
    """Log-log T(t), R(t) so far, in the box (x0, y0, x1, y1)."""
    pts = [(t, T, R) for t, T, R in history if t > 0 and T > 0]
    x0, y0, x1, y1 = arr_box
    small = font(max(8, round(11 * unit)))
    m_left, m_bottom, m_top = round(34 * unit), round(18 * unit), round(8 * unit)
    px0, px1, py0, py1 = x0 + m_left, x1 - round(8 * unit), y0 + m_top, y1 - m_bottom
    draw.rectangle([px0, py0, px1, py1], outline=DIM)
    draw.text((px0 + 4, py0 + 2), "T", font=small, fill=T_COLOUR)
    draw.text((px0 + 4 + round(14 * unit), py0 + 2), "R", font=small, fill=R_COLOUR)
    draw.text(((px0 + px1) / 2, y1 - 1), "t", font=small, fill=DIM, anchor="md")
    if len(pts) < 2:
        return
    t = np.log10([p[0] for p in pts])
    T = np.log10([p[1] for p in pts])
    R = np.log10([max(p[2], 1e-300) for p in pts])
    tlo, thi = t[0], max(t[-1], t[0] + 1.0)
    vals = np.concatenate([T, R[np.isfinite(R) & (R > -299)]])
    vlo, vhi = math.floor(vals.min()), math.ceil(vals.max())
    if vhi - vlo < 1:
        vhi = vlo + 1

    def xy(lt, lv):
        return (px0 + (lt - tlo) / (thi - tlo) * (px1 - px0), py1 - (lv - vlo) / (vhi - vlo) * (py1 - py0))

    step = max(1, math.ceil((vhi - vlo) / 4))
    for d in range(vlo, vhi + 1, step):
        _, y = xy(tlo, d)
        draw.line([(px0 - 3, y), (px0, y)], fill=DIM)
        draw.text((px0 - 4, y), f"1e{d}", font=small, fill=DIM, anchor="rm")
    tstep = max(1, math.ceil((thi - tlo) / 4))
    for d in range(math.ceil(tlo), math.floor(thi) + 1, tstep):
        x, _ = xy(d, vlo)
        draw.line([(x, py1), (x, py1 + 3)], fill=DIM)
        draw.text((x, py1 + 3), f"1e{d}", font=small, fill=DIM, anchor="ma")
    for series, col in ((T, T_COLOUR), (R, R_COLOUR)):
        line = [xy(a, b) for a, b in zip(t, series) if b > -299]
        if len(line) >= 2:
            draw.line(line, fill=col, width=max(1, round(2 * unit)))


def compose(frame: np.ndarray, settings: RenderSettings, info: FrameInfo | None) -> np.ndarray:
    """Caption, legend and inset on a rendered (H, W, 4) RGBX frame; returns a new RGBX array."""
    arr = np.array(frame, dtype=np.uint8, copy=True)
    h, w = arr.shape[:2]
    unit = h / 720.0
    pad = round(10 * unit)
    big, body = font(max(10, round(20 * unit)), bold=True), font(max(9, round(17 * unit)))
    lines = caption_lines(info) if (settings.caption and info is not None) else []
    title = settings.title if settings.title is not None else (info.title if info else "")
    inset_box = None
    if settings.caption and info is not None:
        height = round((30 + 24 * len(lines)) * unit) if title else round((8 + 24 * len(lines)) * unit)
        _darken(arr, (0, 0, round(560 * unit), height + pad))
    if settings.inset_plot and info is not None:
        iw, ih = round(300 * unit), round(190 * unit)
        inset_box = (w - iw - pad, h - ih - pad, w - pad, h - pad)
        _darken(arr, inset_box)
    if settings.legend and settings.colouring in colour.LABELS:
        _darken(arr, (0, h - round(175 * unit), round(330 * unit), h), factor=0.6)
    arr[..., 3] = 255
    image = Image.fromarray(arr, "RGBA")
    draw = ImageDraw.Draw(image)
    y = pad
    if title and (settings.caption or settings.title):
        draw.text((pad, y), title, font=big, fill=TEXT)
        y += round(30 * unit)
    for line in lines:
        draw.text((pad, y), line, font=body, fill=TEXT)
        y += round(24 * unit)
    if settings.legend:
        _legend(draw, image, settings, unit)
    if inset_box is not None:
        _inset(draw, inset_box, info.history, unit)
    return np.asarray(image)


def rgb(frame: np.ndarray) -> np.ndarray:
    """Contiguous (H, W, 3) copy of an RGBX frame (for PNG files)."""
    return np.ascontiguousarray(frame[..., :3])
