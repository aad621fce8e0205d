"""Confidence intervals of success rates."""

from __future__ import annotations

import math

__all__ = ["wilson_interval"]


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (Wilson 1927).

    The set of rates p for which the observed rate s/n is within ``z`` standard errors
    sqrt(p (1 - p) / n) of p. Unlike the normal (Wald) interval it stays inside [0, 1] and
    does not collapse to a point at 0 or n successes, which small trial counts give often.

    Parameters
    ----------
    successes
        Number of successes s, 0 <= s <= n.
    n
        Number of trials, at least 1.
    z
        Standard normal quantile (1.96: a 95 % two-sided interval).

    Returns
    -------
    (float, float)
        Lower and upper bounds of the rate, in [0, 1].

    Raises
    ------
    ValueError
        If n < 1, s is outside [0, n] or z is not positive.
    """
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n}")
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in [0, n = {n}], got {successes}")
    if not z > 0:
        raise ValueError(f"z must be positive, got {z}")
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high
