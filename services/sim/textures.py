"""Procedural textures: floor surfaces (randomised per world) and the landing-pad / decoy patterns.

Textures are written once per world into a temporary folder and loaded by pybullet; a world keeps a fixed set and
scenes pick from it, because every `loadTexture` stays in the renderer's memory until disconnect.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

FLOOR_KINDS = ("concrete", "tiles", "checker", "planks", "speckle", "plain")
TEX = 512


def floor_texture(kind: str, rng: np.random.Generator) -> NDArray[np.uint8]:
    base = float(rng.uniform(90, 190))
    contrast = float(rng.uniform(15, 50))
    img = np.full((TEX, TEX), base, np.float32)
    if kind == "tiles":
        n = int(rng.integers(4, 12))
        step = TEX // n
        yy, xx = np.mgrid[0:TEX, 0:TEX]
        img[((yy % step) < 5) | ((xx % step) < 5)] -= contrast
    elif kind == "checker":
        n = int(rng.integers(4, 16))
        yy, xx = np.mgrid[0:TEX, 0:TEX] // (TEX // n)
        img += np.where((yy + xx) % 2 == 0, contrast / 2, -contrast / 2)
    elif kind == "planks":
        n = int(rng.integers(6, 20))
        rows = np.arange(TEX) // (TEX // n)
        shade = rng.uniform(-contrast / 2, contrast / 2, size=n + 1)
        img += shade[rows][:, None]
        img[:: TEX // n, :] -= contrast
    elif kind == "speckle":
        dots = rng.random((TEX, TEX)) < 0.02
        img[dots] -= contrast * 1.5
    if kind != "plain":
        noise = rng.normal(0, contrast / 4, size=(TEX // 8, TEX // 8)).astype(np.float32)
        img += cv2.resize(noise, (TEX, TEX), interpolation=cv2.INTER_CUBIC)
        img += rng.normal(0, 3, size=(TEX, TEX)).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


def pattern_texture(pattern: str) -> NDArray[np.uint8]:
    """The landing pad is a dark square with a white ring and a white 'H'; decoys share its colours, not its
    layout, so a landing model has to learn the layout."""
    img = np.full((TEX, TEX), 30, np.uint8)
    c = TEX // 2
    if pattern == "pad":
        cv2.circle(img, (c, c), int(TEX * 0.42), 235, thickness=int(TEX * 0.05))
        w, h, t = int(TEX * 0.16), int(TEX * 0.24), int(TEX * 0.06)
        cv2.rectangle(img, (c - w, c - h), (c - w + t, c + h), 235, -1)
        cv2.rectangle(img, (c + w - t, c - h), (c + w, c + h), 235, -1)
        cv2.rectangle(img, (c - w, c - t // 2), (c + w, c + t // 2), 235, -1)
    elif pattern == "decoy_checker":
        yy, xx = np.mgrid[0:TEX, 0:TEX] // (TEX // 4)
        img[(yy + xx) % 2 == 0] = 235
    elif pattern == "decoy_ring":
        for r in (0.42, 0.28, 0.14):
            cv2.circle(img, (c, c), int(TEX * r), 235, thickness=int(TEX * 0.04))
    elif pattern == "decoy_cross":
        t = int(TEX * 0.07)
        cv2.line(img, (int(TEX * 0.15), int(TEX * 0.15)), (int(TEX * 0.85), int(TEX * 0.85)), 235, t)
        cv2.line(img, (int(TEX * 0.85), int(TEX * 0.15)), (int(TEX * 0.15), int(TEX * 0.85)), 235, t)
    else:
        raise ValueError(f"unknown pattern {pattern!r}")
    cv2.rectangle(img, (0, 0), (TEX - 1, TEX - 1), 235, thickness=int(TEX * 0.02))
    return img


def write_png(img: NDArray[np.uint8], path: Path) -> str:
    rgb = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    cv2.imwrite(str(path), rgb)
    return str(path)


def lighting_field(h: int, w: int, gain: float, gradient: tuple[float, float], gamma: float) -> NDArray[np.float32]:
    """Per-pixel brightness multiplier: global gain times a linear ramp (light from one side)."""
    ys = np.linspace(-0.5, 0.5, h, dtype=np.float32)[:, None]
    xs = np.linspace(-0.5, 0.5, w, dtype=np.float32)[None, :]
    ramp = 1.0 + gradient[0] * xs + gradient[1] * ys
    return (gain * np.clip(ramp, 0.2, 3.0)).astype(np.float32)


def apply_lighting(
    grey: NDArray[np.uint8], field: NDArray[np.float32], gamma: float, noise_sigma: float, rng: np.random.Generator
) -> NDArray[np.uint8]:
    img = cv2.multiply(grey.astype(np.float32), field)
    if noise_sigma > 0:
        img += rng.standard_normal(img.shape, dtype=np.float32) * np.float32(noise_sigma)
    out = cv2.convertScaleAbs(img)  # rounds and saturates to 0..255
    if not math.isclose(gamma, 1.0):
        lut = np.clip(255.0 * np.power(np.arange(256) / 255.0, gamma) + 0.5, 0, 255).astype(np.uint8)
        out = cv2.LUT(out, lut)
    return out
