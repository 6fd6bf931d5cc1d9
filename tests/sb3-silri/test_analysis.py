"""Small pieces of sb3_silri.analysis that the benchmark scripts' numbers rest on."""

import math

import numpy as np
import pytest

from sb3_silri.analysis.constraint import rank_correlation


def test_rank_correlation_is_spearmans():
    values = np.array([0.3, 0.1, 5.0, 2.0, 0.7])
    assert rank_correlation(values, values**3) == pytest.approx(1.0)
    assert rank_correlation(values, -np.log(values)) == pytest.approx(-1.0)
    # Ranks (2, 1, 5, 4, 3) against (1, 2, 3, 4, 5): d = (1, −1, 2, 0, −2), 1 − 6·Σd²/(n(n² − 1)) = 1 − 60/120.
    assert rank_correlation(values, np.arange(5.0)) == pytest.approx(0.5)
    assert math.isnan(rank_correlation(values, np.ones(5)))
