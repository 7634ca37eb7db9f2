"""Chi-square quantiles, computed (no table, no scipy): the gates of the filter and the
thresholds of the GPS monitor for any probability and any small number of degrees of freedom.
Pure functions."""

from __future__ import annotations

import math
from functools import lru_cache


def chi2_cdf(x: float, dof: int) -> float:
    """P(X <= x) for X chi-square with ``dof`` (1..50) degrees of freedom, in closed form: the
    regularized lower gamma function P(dof/2, x/2) by its finite series (even dof) or the error
    function and its series (odd dof)."""
    if dof < 1 or dof > 50:
        raise ValueError(f"degrees of freedom must be 1..50, not {dof}")
    if x <= 0.0:
        return 0.0
    h = 0.5 * x
    if dof % 2 == 0:                       # 1 - e^-h sum_{i<k} h^i / i!
        term, total = 1.0, 1.0
        for i in range(1, dof // 2):
            term *= h / i
            total += term
        return max(0.0, 1.0 - math.exp(-h) * total)
    # odd: erf(sqrt h) - e^-h sum_{i=1}^{(k-1)/2} h^(i-1/2) / Gamma(i + 1/2)
    total = 0.0
    term = math.sqrt(h) / math.gamma(1.5)
    for i in range(1, (dof - 1) // 2 + 1):
        total += term
        term *= h / (i + 0.5)
    return min(1.0, max(0.0, math.erf(math.sqrt(h)) - math.exp(-h) * total))


@lru_cache(maxsize=256)
def chi2_quantile(probability: float, dof: int) -> float:
    """The ``probability`` quantile (0 < p < 1) of the chi-square distribution with ``dof``
    degrees of freedom, by bisection on :func:`chi2_cdf` to 1e-10 relative."""
    if not 0.0 < probability < 1.0:
        raise ValueError(f"a gate probability lies strictly between 0 and 1, not {probability}")
    lo, hi = 0.0, max(4.0 * dof, 10.0)
    while chi2_cdf(hi, dof) < probability:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if chi2_cdf(mid, dof) < probability:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-10 * hi:
            break
    return 0.5 * (lo + hi)
