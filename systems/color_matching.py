"""Color matching of the segmenter: the shading-tolerant distance between a segment's mean
color and the palette, the palette entry each segment matches, the palette entry taken for
the target's color, and the white balance that undoes the light's color cast and brightness,
estimated from the table's pixels of known nominal color."""

import numpy as np

# Saturated pixels (saturated_pixels): a channel is at the image's full scale within this of
# its highest value, if that is at least SATURATED_MIN_LEVEL (of [0, 1]; the exposure and
# white-balance gains after the clip move a few percent, 2 to 3 standard deviations of the
# d435 model's). A saturated channel was at least that bright; how much more the image does
# not say (a bright orange's red under a warm light).
SATURATED_BAND = 0.03
SATURATED_MIN_LEVEL = 0.85


def saturated_pixels(flat_rgb: np.ndarray) -> np.ndarray:
    """(N, 3) bool: the channels of the pixels (N, 3 in [0, 1]) at the image's full scale. A
    camera clips a channel at a level that its gains after the clip (exposure, white balance)
    move off 1; that level is taken as the channel's highest value in the image (its 99.95th
    percentile, above the odd hot pixel), when that is at least SATURATED_MIN_LEVEL, and a
    pixel within SATURATED_BAND of it is at full scale. (A channel that no pixel clips but
    whose brightest pixels come near SATURATED_MIN_LEVEL has those pixels flagged: they count
    as lower bounds, which costs the match little so near the top of the range.)"""
    flat_rgb = np.asarray(flat_rgb, float).reshape(-1, 3)
    if not len(flat_rgb):
        return np.zeros((0, 3), bool)
    # the percentile from a histogram of 1/255 bins (the image's own steps): no sort
    q = np.clip(np.rint(flat_rgb * 255.0), 0, 255).astype(np.int64)
    level = np.empty(3)
    for c in range(3):
        below = np.cumsum(np.bincount(q[:, c], minlength=256))
        level[c] = np.searchsorted(below, 0.9995 * len(q)) / 255.0
    return (flat_rgb >= level - SATURATED_BAND) & (level >= SATURATED_MIN_LEVEL)


def color_distance(
    mean_rgb: np.ndarray,
    palette: np.ndarray,
    brightness_weight: float,
    censored: np.ndarray | None = None,
    dark_weight: float | None = None,
) -> np.ndarray:
    """(K, C) distance between K mean colors and C palette colors, tolerant of shading: the chord
    between the unit RGB directions (hue and saturation) plus `brightness_weight` times the
    absolute log ratio of the norms (brightness), `dark_weight` times it for a color darker
    than the palette's (None or negative: brightness_weight; a face turned from the light is
    darker than the table it was balanced by, by a factor that nothing in the image bounds).
    The scenario checks compare two nominal colors, lit alike, with the symmetric distance.

    censored: (K, 3) bool, the channels of each mean color that are only lower bounds (the
    camera saturated them, SATURATED; None: none is). Against each palette color, such a
    channel is taken as what that color would have at the brightness the other channels give
    it (least squares), where that is more than the lower bound: a saturated channel does not
    count against a color that would saturate it, but does against one that would not."""
    m = np.asarray(mean_rgb, float).reshape(-1, 3)
    p = np.asarray(palette, float).reshape(-1, 3)
    npal = np.linalg.norm(p, axis=1) + 1e-6  # (C,)
    nm = np.linalg.norm(m, axis=1, keepdims=True) + 1e-6
    chord = np.linalg.norm((m / nm)[:, None, :] - (p / npal[:, None])[None, :, :], axis=2)
    d = chord + _brightness_term(nm / npal[None, :], brightness_weight, dark_weight)
    rows = np.zeros(len(m), bool) if censored is None else np.asarray(censored, bool).any(axis=1)
    if rows.any():  # the colors with a censored channel, against each palette color
        mc = uncensored_colors(m[rows], p, np.asarray(censored, bool).reshape(-1, 3)[rows])
        nc = np.linalg.norm(mc, axis=2) + 1e-6  # (k, C)
        chord = np.linalg.norm(mc / nc[:, :, None] - (p / npal[:, None])[None, :, :], axis=2)
        d[rows] = chord + _brightness_term(nc / npal[None, :], brightness_weight, dark_weight)
    return d


def _brightness_term(ratio: np.ndarray, weight: float, dark_weight: float | None) -> np.ndarray:
    """weight |log ratio| for ratios above 1, dark_weight (None or negative: weight) |log ratio|
    below."""
    log_ratio = np.log(ratio)
    dark = weight if dark_weight is None or dark_weight < 0 else dark_weight
    return np.where(log_ratio > 0, weight * log_ratio, -dark * log_ratio)


def uncensored_colors(mean_rgb: np.ndarray, palette: np.ndarray, censored: np.ndarray):
    """(K, C, 3) each of the K colors as seen against each of the C palette colors: a censored
    channel (K, 3 bool; a lower bound) raised to s times the palette's, s the scale that fits
    the palette color to the uncensored channels in least squares (to all channels when all are
    censored), where that is above the bound; uncensored channels as they are."""
    m, p = mean_rgb[:, None, :], palette[None, :, :]
    free = (~censored)[:, None, :].astype(float)
    free = np.where(free.sum(axis=2, keepdims=True) > 0, free, 1.0)
    s = (m * p * free).sum(axis=2) / np.maximum((p * p * free).sum(axis=2), 1e-12)  # (K, C)
    raised = np.maximum(m, s[:, :, None] * p)
    return np.where(censored[:, None, :], raised, np.broadcast_to(m, raised.shape))


def match_colors(
    mean_rgb: np.ndarray,
    palette: np.ndarray,
    max_dist: float,
    brightness_weight: float,
    censored: np.ndarray | None = None,
    dark_weight: float | None = None,
) -> np.ndarray:
    """(K,) index of the nearest palette color of each mean color, -1 when none is within
    max_dist (censored, dark_weight: color_distance's)."""
    if len(palette) == 0:
        return np.full(len(mean_rgb), -1, int)
    d = color_distance(mean_rgb, palette, brightness_weight, censored, dark_weight)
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
