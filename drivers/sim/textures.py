"""Procedural textures (wallpaper patterns and posters) as PNG bytes for MuJoCo's asset table.

Every image is a pure function of its parameters and a seed taken from its name, so a world
looks the same in every run and process. The images are handed to
``MjModel.from_xml_string(xml, assets)``; nothing is written to disk.
"""

from __future__ import annotations

import math
import zlib

import cv2
import numpy as np
import numpy.typing as npt

from drivers.sim.spec import MaterialSpec, PosterSpec

__all__ = ["pattern_image", "png_bytes", "poster_image"]

Image = npt.NDArray[np.uint8]
SIZE_PX = 256


def _bgr(rgb: tuple[float, float, float]) -> tuple[int, int, int]:
    return round(rgb[2] * 255), round(rgb[1] * 255), round(rgb[0] * 255)


def _rng(name: str) -> np.random.Generator:
    return np.random.default_rng(zlib.crc32(name.encode("utf-8")))


def _vary(rng: np.random.Generator, colour: tuple[int, int, int], amount: float) -> tuple[int, int, int]:
    scale = 1.0 + rng.uniform(-amount, amount)
    b, g, r = (int(np.clip(v * scale, 0, 255)) for v in colour)
    return b, g, r


def pattern_image(material: MaterialSpec) -> Image:
    """A tileable BGR image of one period of the material's generated texture."""
    rng = _rng(material.name)
    c1, c2 = _bgr(material.rgb1), _bgr(material.rgb2)
    n = SIZE_PX
    img = np.empty((n, n, 3), np.uint8)
    img[:] = c2
    kind = material.texture
    if kind == "bricks":
        rows, cols = 8, 4
        bh, bw = n // rows, n // cols
        for r in range(rows):
            shift = (bw // 2) * (r % 2)
            for k in range(-1, cols + 1):
                x0 = k * bw + shift
                cv2.rectangle(img, (x0 + 2, r * bh + 2), (x0 + bw - 3, r * bh + bh - 3), _vary(rng, c1, 0.15), -1)
    elif kind == "stripes":
        x = 0
        while x < n:
            width = int(rng.choice([8, 16, 32]))
            colour = c1 if (x // 8) % 2 == 0 else _vary(rng, c2, 0.1)
            img[:, x:x + width] = colour
            x += width
    elif kind == "tiles":
        k = 4
        step = n // k
        for r in range(k):
            for q in range(k):
                cv2.rectangle(img, (q * step + 3, r * step + 3), (q * step + step - 4, r * step + step - 4),
                              _vary(rng, c1, 0.12), -1)
    elif kind == "dots":
        img[:] = c1
        for r in range(4):
            for q in range(4):
                centre = (q * n // 4 + n // 8 + (n // 8 if r % 2 else 0), r * n // 4 + n // 8)
                cv2.circle(img, (centre[0] % n, centre[1]), n // 20, c2, -1, cv2.LINE_AA)
    elif kind in ("wood", "planks"):
        _wood(img, rng, c1, c2, planks=kind == "planks")
    elif kind == "zigzag":
        img[:] = c1
        for y0 in range(-n, n, n // 4):
            pts = np.array([[x, y0 + (n // 8 if (x // (n // 8)) % 2 else 0)] for x in range(0, n + 1, n // 8)],
                           np.int32)
            cv2.polylines(img, [pts], False, c2, n // 24, cv2.LINE_AA)
    elif kind == "noise":
        coarse = np.tile(rng.random((n // 16, n // 16)), (3, 3))  # tile before smoothing: it wraps
        smooth = cv2.resize(coarse, (3 * n, 3 * n), interpolation=cv2.INTER_CUBIC)[n:2 * n, n:2 * n]
        t = np.clip(smooth, 0, 1)[..., None]
        img[:] = (np.array(c1) * t + np.array(c2) * (1 - t)).astype(np.uint8)
    else:
        raise ValueError(f"not a generated texture: {kind!r}")
    return img


def _wood(img: Image, rng: np.random.Generator, c1: tuple[int, int, int], c2: tuple[int, int, int],
          *, planks: bool) -> None:
    n = img.shape[0]
    y = np.arange(n)[:, None].astype(np.float64)
    x = np.arange(n)[None, :].astype(np.float64)
    phase = rng.uniform(0, 2 * math.pi)
    grain = 0.5 + 0.5 * np.sin(2 * math.pi * (y / n * 12 + 0.4 * np.sin(2 * math.pi * x / n * 2 + phase)))
    t = grain[..., None] ** 2
    img[:] = (np.array(c1) * (1 - 0.5 * t) + np.array(c2) * 0.5 * t).astype(np.uint8)
    if planks:
        for k in range(4):
            img[k * n // 4: k * n // 4 + 2, :] = c2
            offset = int(rng.integers(0, n))
            img[k * n // 4:(k + 1) * n // 4, offset:offset + 2] = c2


_PALETTE = [(0.85, 0.2, 0.15), (0.95, 0.75, 0.1), (0.1, 0.45, 0.8), (0.15, 0.65, 0.3),
            (0.55, 0.2, 0.65), (0.95, 0.5, 0.1), (0.1, 0.1, 0.12), (0.95, 0.95, 0.92),
            (0.2, 0.75, 0.8), (0.85, 0.4, 0.6)]


def poster_image(poster: PosterSpec) -> Image:
    """A distinctive picture for a poster (deterministic in its name and style)."""
    rng = _rng(f"poster:{poster.name}")
    w_m, h_m = poster.size
    h = 256
    w = max(32, round(h * w_m / h_m))
    colours = [_bgr(_PALETTE[i]) for i in rng.permutation(len(_PALETTE))]
    img = np.empty((h, w, 3), np.uint8)
    img[:] = colours[0]
    style = poster.style
    if style == "abstract":
        for i in range(12):
            colour = colours[1 + i % (len(colours) - 1)]
            if rng.random() < 0.5:
                p0 = (int(rng.integers(0, w)), int(rng.integers(0, h)))
                p1 = (p0[0] + int(rng.integers(20, w // 2 + 21)), p0[1] + int(rng.integers(20, h // 2 + 21)))
                cv2.rectangle(img, p0, p1, colour, -1)
            else:
                cv2.circle(img, (int(rng.integers(0, w)), int(rng.integers(0, h))),
                           int(rng.integers(10, h // 4)), colour, -1, cv2.LINE_AA)
    elif style == "stripes":
        band = int(rng.integers(18, 40))
        for k, x in enumerate(range(-h, w + h, band)):
            pts = np.array([[x, 0], [x + band, 0], [x + band - h, h], [x - h, h]], np.int32)
            cv2.fillConvexPoly(img, pts, colours[k % 4], cv2.LINE_AA)
    elif style == "grid":
        xs = sorted({0, w, *(int(v) for v in rng.integers(w // 6, w - w // 6, 3))})
        ys = sorted({0, h, *(int(v) for v in rng.integers(h // 6, h - h // 6, 3))})
        for i in range(len(xs) - 1):
            for j in range(len(ys) - 1):
                colour = colours[int(rng.integers(0, 5))] if rng.random() < 0.6 else colours[7]
                cv2.rectangle(img, (xs[i], ys[j]), (xs[i + 1], ys[j + 1]), colour, -1)
                cv2.rectangle(img, (xs[i], ys[j]), (xs[i + 1], ys[j + 1]), (20, 20, 20), 4)
    elif style == "circles":
        centre = (int(rng.integers(w // 4, 3 * w // 4)), int(rng.integers(h // 4, 3 * h // 4)))
        for k, radius in enumerate(range(int(1.2 * max(w, h)), 5, -18)):
            cv2.circle(img, centre, radius, colours[k % 5], -1, cv2.LINE_AA)
    else:  # landscape
        sky = np.linspace(0, 1, h // 2)[:, None, None]
        top, bottom = np.array(colours[2], float), np.array(_bgr((0.95, 0.9, 0.8)), float)
        img[: h // 2] = (top * (1 - sky) + bottom * sky).astype(np.uint8)
        img[h // 2:] = colours[3]
        cv2.circle(img, (int(rng.integers(w // 5, 4 * w // 5)), h // 5), h // 10, _bgr((1.0, 0.85, 0.2)), -1)
        for k in range(3):
            peak = (int(rng.integers(0, w)), int(rng.integers(h // 4, h // 2)))
            pts = np.array([[peak[0] - w, h * 3 // 5], peak, [peak[0] + w, h * 3 // 5]], np.int32)
            cv2.fillConvexPoly(img, pts, colours[4 + k], cv2.LINE_AA)
    cv2.rectangle(img, (0, 0), (w - 1, h - 1), (25, 25, 25), 6)  # a frame
    return img


def png_bytes(image: Image) -> bytes:
    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return bytes(encoded.tobytes())
