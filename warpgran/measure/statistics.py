"""The one estimator of a mean and its standard error across independent realisations.

Both the result file's ``/observables/summary`` (:mod:`warpgran.ensemble.io`) and the analysis
(:mod:`warpgran.analysis`) use it, so the two never disagree. Pure numpy.
"""

from __future__ import annotations

import numpy as np


def realisation_mean_error(sums: np.ndarray, counts: np.ndarray) -> tuple[float, float]:
    """Mean over all samples of independent realisations and its standard error.

    mean = sum_g S_g / sum_g n_g; the error treats each realisation's mean S_g / n_g as one
    independent sample (the ratio estimator's linearised variance,
    sum_g n_g^2 (m_g - mean)^2 / (sum n_g)^2 * R/(R-1)). Time correlation within a realisation
    then does not bias the error. NaN error for fewer than 2 realisations.
    """
    S = np.asarray(sums, dtype=np.float64)
    n = np.asarray(counts, dtype=np.float64)
    keep = n > 0
    S, n = S[keep], n[keep]
    N = n.sum()
    mean = S.sum() / N if N > 0 else np.nan
    R = len(n)
    if R < 2:
        return float(mean), float("nan")
    m = S / n
    var = np.sum(n**2 * (m - mean) ** 2) / N**2 * R / (R - 1)
    return float(mean), float(np.sqrt(var))
