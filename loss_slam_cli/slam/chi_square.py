"""The chi-square quantile that sets the position gates (association, duplicate merging, revival).

scipy.stats.chi2.ppf(p, dof) is 2 * gammaincinv(dof / 2, p) for 0 < p < 1; it is computed here from scipy.special
directly (the same bits), because importing scipy.stats costs about a second of CPU at every start.
"""

from __future__ import annotations

from scipy.special import gammaincinv


def chi2_quantile(p: float, dof: int) -> float:
    """The value a chi-square variable with `dof` degrees of freedom stays below with probability p (0 < p < 1)."""
    if not 0.0 < p < 1.0:
        raise ValueError(f"a chi-square quantile needs 0 < p < 1, got {p}")
    return float(2.0 * gammaincinv(dof / 2.0, p))
