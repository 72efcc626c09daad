"""Normalisation of the raw grasp metrics and the suitability metric m_suit (thesis 001,
Sec. 3.5.2.4, 3.5.3): min-max or z-score parameters from a demonstration set's pairs
(Eq. 3.14-3.15), d_sim* = d_rot* + d_cp* (3.16) and m_suit, its mean over the demonstrations
or over the best k by d_reg (3.17). Lower m_suit = more suitable."""

from dataclasses import dataclass

import numpy as np

NORMALIZATIONS = ("minmax", "zscore")


@dataclass
class NormParams:
    min: float
    max: float
    mean: float
    std: float

    @staticmethod
    def of(values) -> "NormParams":
        v = np.asarray(values, float)
        if v.size == 0:
            raise ValueError("normalisation needs at least one demonstration pair")
        return NormParams(float(v.min()), float(v.max()), float(v.mean()), float(v.std()))

    def apply(self, x, kind: str):
        x = np.asarray(x, float)
        if kind == "minmax":
            return (x - self.min) / max(self.max - self.min, 1e-12)
        if kind == "zscore":
            return (x - self.mean) / max(self.std, 1e-12)
        raise ValueError(f"unknown normalization '{kind}' (allowed: {', '.join(NORMALIZATIONS)})")


def rot_key(symmetric: bool) -> str:
    """The d_rot a score uses: "d_rot_sym" (the gripper's 180-deg symmetry counted, past the
    thesis) or the thesis's "d_rot"."""
    return "d_rot_sym" if symmetric else "d_rot"


def norm_params_from_pairs(pair_values) -> NormParams:
    """Parameters from the n(n-1)/2 values of a metric over a demonstration set's pairs."""
    return NormParams.of(pair_values)


def m_suit(
    d_rot,
    d_cp,
    d_reg,
    rot_params: NormParams,
    cp_params: NormParams,
    normalization="minmax",
    k=None,
):
    """Eq. 3.16-3.17 for one candidate against n demonstrations (arrays of length n): the mean
    of d_rot* + d_cp* over all demonstrations, or over the k with the lowest d_reg. Returns
    (m_suit, mean d_rot*, mean d_cp*, indices used)."""
    d_rot, d_cp, d_reg = (np.asarray(a, float) for a in (d_rot, d_cp, d_reg))
    idx = (
        np.arange(len(d_rot))
        if k is None or k >= len(d_rot)
        else np.argsort(d_reg, kind="stable")[:k]
    )
    r = rot_params.apply(d_rot[idx], normalization)
    c = cp_params.apply(d_cp[idx], normalization)
    return float(np.mean(r + c)), float(np.mean(r)), float(np.mean(c)), idx
