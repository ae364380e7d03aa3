"""Procedural, tileable textures as numpy images.

Scenes name a texture (``Part.texture`` / ``Room.floor_texture``) instead of shipping image files, so a scene
stays pure data and every image is reproducible from ``(name, color, size, seed)``. All images tile
seamlessly (noise is periodic), because floors and walls repeat them every :data:`TEXTURE_REPEAT_M` metres.
"""

from __future__ import annotations

import zlib

import numpy as np

TEXTURES: tuple[str, ...] = ("wood", "tiles", "carpet", "plaster", "marble", "bath_tiles")

#: Metres of surface covered by one copy of each texture (used for UVs in :mod:`.meshes`).
TEXTURE_REPEAT_M: dict[str, float] = {
    "wood": 1.0,  # 5 planks of 0.2 m
    "tiles": 1.0,  # 2 x 2 tiles of 0.5 m
    "carpet": 0.5,
    "plaster": 1.0,
    "marble": 1.0,
    "bath_tiles": 0.6,  # 6 x 6 tiles of 0.1 m
}


def _rng(name: str, seed: int) -> np.random.Generator:
    return np.random.default_rng([zlib.crc32(name.encode()), int(seed) & 0xFFFFFFFF])


def periodic_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """Bilinear value noise in [0, 1] that wraps around at the image borders."""
    grid = rng.random((cells, cells))
    t = np.arange(size) * cells / size
    i0 = np.floor(t).astype(int)
    f = t - i0
    f = f * f * (3 - 2 * f)  # smoothstep
    i1 = (i0 + 1) % cells
    rows0 = grid[i0] * (1 - f)[:, None] + grid[i1] * f[:, None]
    return rows0[:, i0] * (1 - f)[None, :] + rows0[:, i1] * f[None, :]


def fractal_noise(
    rng: np.random.Generator, size: int, base: int = 4, octaves: int = 4
) -> np.ndarray:
    out = np.zeros((size, size))
    amp, total = 1.0, 0.0
    for o in range(octaves):
        cells = min(base * 2**o, size)
        out += amp * periodic_noise(rng, size, cells)
        total += amp
        amp *= 0.5
    return out / total


def _wood(rng, size):
    planks = 5
    v = np.arange(size)[:, None] / size * planks  # across planks (rows)
    u = np.arange(size)[None, :] / size  # along planks
    row = np.floor(v).astype(int) % planks
    shade = (0.85 + 0.3 * rng.random(planks))[row]
    offsets = rng.random(planks)[row]
    grain_noise = fractal_noise(rng, size, base=4, octaves=3)
    grain = 0.5 + 0.5 * np.sin(2 * np.pi * (v * 3.0 + grain_noise * 4.0 + offsets * 7))
    img = shade * (0.88 + 0.12 * grain)
    seam = (v - np.floor(v)) < 0.025
    joint = np.abs(((u + offsets) % 1.0) - 0.5) < 0.004
    img = np.where(seam | joint, img * 0.55, img)
    return img


def _tiles(rng, size, n, grout_frac, grout_level):
    t = np.arange(size) / size * n
    fx = t - np.floor(t)
    g = (fx < grout_frac) | (fx > 1 - grout_frac)
    grout = g[:, None] | g[None, :]
    tid = np.floor(t).astype(int)
    shade = 0.92 + 0.12 * rng.random((n, n))
    img = shade[tid[:, None], tid[None, :]] * (0.95 + 0.05 * fractal_noise(rng, size, 8, 3))
    return np.where(grout, grout_level, img)


def _carpet(rng, size):
    return (
        0.8
        + 0.25 * fractal_noise(rng, size, base=32, octaves=3)
        + 0.1 * (rng.random((size, size)) - 0.5)
    )


def _plaster(rng, size):
    return 0.93 + 0.09 * fractal_noise(rng, size, base=4, octaves=5)


def _marble(rng, size):
    n = fractal_noise(rng, size, base=4, octaves=5)
    x = np.arange(size)[None, :] / size
    y = np.arange(size)[:, None] / size
    veins = np.abs(np.sin(2 * np.pi * (x + y) + 8.0 * n))
    return 0.82 + 0.18 * veins**0.4


def texture_image(name: str, color, size: int = 256, seed: int = 0) -> np.ndarray:
    """A ``(size, size, 3)`` uint8 image of texture ``name`` tinted with sRGB ``color`` (values in [0, 1])."""
    if name not in TEXTURES:
        raise ValueError(f"texture {name!r} is not one of {TEXTURES}")
    rng = _rng(name, seed)
    if name == "wood":
        lum = _wood(rng, size)
    elif name == "tiles":
        lum = _tiles(rng, size, 2, 0.012, 0.7)
    elif name == "bath_tiles":
        lum = _tiles(rng, size, 6, 0.03, 1.08)
    elif name == "carpet":
        lum = _carpet(rng, size)
    elif name == "plaster":
        lum = _plaster(rng, size)
    else:
        lum = _marble(rng, size)
    rgb = np.asarray(color, dtype=float)[:3]
    img = np.clip(lum[:, :, None] * rgb[None, None, :], 0.0, 1.0)
    return (img * 255.0 + 0.5).astype(np.uint8)


def encode_png(img: np.ndarray) -> bytes:
    """Encode an (h, w, 3) uint8 image as PNG bytes (no imaging library needed)."""
    import struct

    h, w, c = img.shape
    raw = b"".join(b"\x00" + img[r].tobytes() for r in range(h))

    def chunk(tag: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    ctype = {3: 2, 4: 6}[c]
    hdr = struct.pack(">IIBBBBB", w, h, 8, ctype, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", hdr)
        + chunk(b"IDAT", zlib.compress(raw, 6))
        + chunk(b"IEND", b"")
    )
