"""Intervals for the summaries (SPEC section 9): Wilson for rates, bootstrap for medians.

A rate goes out with its 95 % interval and its number of episodes; two rates are called
different only where the data support it (:func:`rates_differ`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy import stats

from swarm_env.validation import check_int

#: Two-sided 95 % normal quantile, SPEC section 9.
Z95 = 1.959964
#: Fixed seed of the bootstrap, so a report is reproducible from its episode lines.
BOOTSTRAP_SEED = 20261215
BOOTSTRAP_RESAMPLES = 2000


def wilson_interval(successes: int, n: int, z: float = Z95) -> list[float] | None:
    """Wilson score interval ``[lo, hi]`` of a binomial rate ``successes / n`` (``None`` when ``n = 0``).

    Raises:
        ValueError: counts that are not integers with ``0 <= successes <= n``.
    """
    check_int("successes", successes)
    check_int("n", n)
    if not 0 <= successes <= n:
        raise ValueError(f"wilson_interval: expected 0 <= successes <= n, got successes={successes}, n={n}")
    if n == 0:
        return None
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return [max(0.0, centre - half), min(1.0, centre + half)]


def bootstrap_median_interval(values: Sequence[float], seed: int = BOOTSTRAP_SEED) -> list[float] | None:
    """Percentile-bootstrap 95 % interval of the median (``None`` for fewer than two values).

    Uses :func:`scipy.stats.bootstrap` with a fixed generator, so the same values always give
    the same interval.
    """
    data = np.asarray([v for v in values if v is not None], dtype=np.float64)
    if len(data) < 2:
        return None
    if np.all(data == data[0]):
        return [float(data[0]), float(data[0])]
    result = stats.bootstrap(
        (data,),
        np.median,
        confidence_level=0.95,
        n_resamples=BOOTSTRAP_RESAMPLES,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    return [float(result.confidence_interval.low), float(result.confidence_interval.high)]


def two_proportion_p_value(k1: int, n1: int, k2: int, n2: int) -> float:
    """Two-sided p-value of the pooled two-proportion z-test of ``k1 / n1`` against ``k2 / n2``."""
    if n1 < 1 or n2 < 1:
        raise ValueError(f"two_proportion_p_value: expected n1, n2 >= 1, got {n1}, {n2}")
    pooled = (k1 + k2) / (n1 + n2)
    spread = math.sqrt(pooled * (1 - pooled) * (1 / n1 + 1 / n2))
    if spread == 0:
        return 1.0
    z = (k1 / n1 - k2 / n2) / spread
    return float(2 * stats.norm.sf(abs(z)))


def rates_differ(k1: int, n1: int, k2: int, n2: int, alpha: float = 0.05) -> bool:
    """Whether two rates differ: non-overlapping Wilson intervals or a two-proportion test below ``alpha``."""
    a, b = wilson_interval(k1, n1), wilson_interval(k2, n2)
    if a is None or b is None:
        return False
    return a[1] < b[0] or b[1] < a[0] or two_proportion_p_value(k1, n1, k2, n2) < alpha


def format_rate(successes: int, n: int) -> str:
    """``"55 % [34, 74] (n = 20)"``: a rate, its Wilson interval in percent and the episode count."""
    interval = wilson_interval(successes, n)
    if interval is None:
        return "— (n = 0)"
    lo, hi = (100 * v for v in interval)
    return f"{100 * successes / n:.0f} % [{lo:.0f}, {hi:.0f}] (n = {n})"
