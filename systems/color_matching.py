"""Color matching of the segmenter: the shading-tolerant distance between a segment's mean
color and the palette, the palette entry each segment matches, the palette entry taken for
the target's color, and the white balance that undoes the light's color cast and brightness,
estimated from the table's pixels of known nominal color."""

import numpy as np


def color_distance(
    mean_rgb: np.ndarray, palette: np.ndarray, brightness_weight: float
) -> np.ndarray:
    """(K, C) distance between K mean colors and C palette colors, tolerant of shading: the chord
    between the unit RGB directions (hue and saturation) plus `brightness_weight` times the
    absolute log ratio of the norms (brightness)."""
    m = np.asarray(mean_rgb, float).reshape(-1, 3)
    p = np.asarray(palette, float).reshape(-1, 3)
    nm = np.linalg.norm(m, axis=1, keepdims=True) + 1e-6
    npal = np.linalg.norm(p, axis=1, keepdims=True) + 1e-6
    chord = np.linalg.norm((m / nm)[:, None, :] - (p / npal)[None, :, :], axis=2)
    bright = np.abs(np.log(nm / npal.T))
    return chord + brightness_weight * bright


def match_colors(
    mean_rgb: np.ndarray, palette: np.ndarray, max_dist: float, brightness_weight: float
) -> np.ndarray:
    """(K,) index of the nearest palette color of each mean color, -1 when none is within
    max_dist."""
    if len(palette) == 0:
        return np.full(len(mean_rgb), -1, int)
    d = color_distance(mean_rgb, palette, brightness_weight)
    best = np.argmin(d, axis=1)
    best[d[np.arange(len(best)), best] > max_dist] = -1
    return best


def target_palette_index(palette, target_rgb) -> int:
    """Index of the palette entry (RGB triples in [0, 1]) taken for the target's color
    target_rgb: the nearest in plain RGB distance, the first of equals."""
    target = np.asarray(target_rgb, float)
    return min(range(len(palette)), key=lambda i: np.linalg.norm(np.subtract(palette[i], target)))


# Largest correction either way of one channel's gain: a camera's auto exposure spans about
# two stops each way; beyond it the table's pixels are taken to be in shadow or glare, not lit.
MAX_GAIN = 4.0


def white_balance_gains(table_rgb: np.ndarray, nominal_rgb, min_pixels: int = 100) -> np.ndarray:
    """(3,) per-channel gains that take the table's observed colors table_rgb (N, 3), in [0, 1],
    to its nominal color: the light's color cast and its brightness undone (the white balance
    and exposure of a camera referenced to a surface of known color), each gain within
    [1 / MAX_GAIN, MAX_GAIN]; ones with fewer than min_pixels table pixels or a nominal color
    with a zero channel. A gain on gamma-encoded values is nearly a gain on linear ones (sRGB is
    a power law but for its darkest values), so the image need not be linearised first."""
    nominal = np.asarray(nominal_rgb, float)
    if len(table_rgb) < min_pixels or nominal.min() <= 0:
        return np.ones(3)
    obs = np.median(np.asarray(table_rgb, float).reshape(-1, 3), axis=0)
    if obs.min() <= 0:
        return np.ones(3)
    return np.clip(nominal / obs, 1.0 / MAX_GAIN, MAX_GAIN)
