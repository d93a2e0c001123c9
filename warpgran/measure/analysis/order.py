"""Order among many intruders (issue 28): bands, pair correlations and contact clusters, from
intruder positions (frames of one realisation or of many; numpy only).

The shaking axis is x, as everywhere (docs/model.md): bands *perpendicular* to the shaking are
stripes of constant x, a density modulated along x, so their structure-factor peak lies on the
k_x axis. Angles alpha are measured from the shaking axis and folded into [0, pi/2] by the
symmetries r -> -r and y -> -y. Units: lengths in sigma_g, wave vectors in 1/sigma_g.

* :func:`structure_factor`: ``S(k) = |sum_j exp(-i k . r_j)|^2 / N`` on the box's k grid
  ``k = 2 pi (n_x, n_y) / L``; an ideal gas has ``<S(k)> = 1`` at every ``k != 0``.
* :func:`band_order`: ``B = (S(k_1 e_x) - S(k_1 e_y)) / (S(k_1 e_x) + S(k_1 e_y))``,
  ``k_1 = 2 pi / L``, the box's smallest wave vector along and across the shaking axis: +1 for
  bands perpendicular to the shaking, -1 for bands along it, 0 on average without order (or the
  largest S on each axis up to ``n_max``, which sees bands of any spacing).
* :func:`band_spacing`: the dominant band spacing ``L / n*``, ``n*`` the ``n`` of the largest
  ``S(2 pi n / L, 0)``, ``n = 1 .. n_max`` (the smallest at a tie: sharp bands put equal weight
  on every harmonic of their fundamental); it grows as bands coarsen.
* :func:`pair_correlation`: ``g(r, alpha)`` of the intruders, normalised by the ideal gas of the
  same number in the same box, so ``g = 1`` without correlation.
* :func:`contact_clusters`: intruders closer than a contact distance, joined across the periodic
  edges; each cluster's size, and the orientation and anisotropy of its gyration tensor.
* :func:`band_series` and :func:`growth`: ``B(t)`` and the band spacing realisation by
  realisation, and whether they still grow (late minus early, errors across realisations).
* :func:`coarsening_law`: how the realisation mean of a growing length follows time, fitted as
  a power ``l = A t^alpha`` and as a logarithm ``l = a + b ln t``, each with the time it takes to
  reach a target length; errors by the jackknife over realisations (times within one are
  correlated, realisations are not).
"""

from __future__ import annotations

import math

import numpy as np

from ..statistics import realisation_mean_error


def _frames(positions) -> np.ndarray:
    """Positions as (frames, N, 2) floats."""
    x = np.asarray(positions, dtype=np.float64)
    if x.ndim == 2:
        x = x[None]
    if x.ndim != 3 or x.shape[-1] != 2:
        raise ValueError(f"positions of shape {np.shape(positions)}: expected (N, 2) or (frames, N, 2)")
    return x


def structure_factor(positions, L: float, n_max: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """``S(k)`` per frame on the k grid ``k = 2 pi (n_x, n_y) / L``, ``|n_x|, |n_y| <= n_max``.

    Returns ``(n, S)``: the integer grid ``n`` (the values of ``n_x`` and ``n_y``, ``-n_max ..
    n_max``) and ``S`` of shape (frames, 2 n_max + 1, 2 n_max + 1), index ``[f, n_x, n_y]`` (offset
    by ``n_max``). ``S(0) = N``. ``S(k) = |rho_k|^2 / N``, ``rho_k = sum_j exp(-i k . r_j)``; the
    phases need no minimum image, since ``k`` is a reciprocal vector of the periodic box.
    """
    x = _frames(positions)
    n = np.arange(-n_max, n_max + 1)
    k = 2.0 * math.pi * n / L
    ex = np.exp(-1j * x[..., 0, None] * k)  # (frames, N, nk): the x factor of each exponential
    ey = np.exp(-1j * x[..., 1, None] * k)
    rho = np.einsum("fja,fjb->fab", ex, ey)  # sum_j exp(-i kx x_j) exp(-i ky y_j)
    return n, np.abs(rho) ** 2 / x.shape[1]


def axis_spectrum(positions, L: float, n_max: int = 8) -> dict:
    """``S(k)`` on the two axes of the k grid, frame by frame: ``S(2 pi n / L, 0)`` ("k_along", a
    density wave along the shaking axis e_x, i.e. bands perpendicular to the shaking) and
    ``S(0, 2 pi n / L)`` ("k_across", bands along the shaking), ``n = 1 .. n_max``; each of shape
    (frames, n_max). The axes' entries of :func:`structure_factor`, computed alone (2 n_max modes
    instead of (2 n_max + 1)^2). An ideal gas gives 1 on both, bands of spacing L / m a peak at
    n = m on one."""
    x = _frames(positions)
    n = np.arange(1, n_max + 1)
    k = 2.0 * math.pi * n / L
    S = [np.abs(np.exp(-1j * x[..., a, None] * k).sum(axis=1)) ** 2 / x.shape[1] for a in (0, 1)]
    return {"n": n, "k_along": S[0], "k_across": S[1]}


def _order(sx: np.ndarray, sy: np.ndarray) -> np.ndarray:
    # B = (S_x - S_y) / (S_x + S_y) of the largest S on each axis over the columns given
    sx, sy = sx.max(axis=1), sy.max(axis=1)
    return (sx - sy) / (sx + sy)


def _spacing(along: np.ndarray, L: float) -> np.ndarray:
    # L / n* of the largest S(2 pi n / L, 0), the smallest n at a tie (1e-9 relative)
    top = along.max(axis=1, keepdims=True)
    first = np.argmax(along >= top * (1.0 - 1e-9), axis=1)  # the first n at the maximum
    return L / (first + 1.0)


def band_order(positions, L: float, n_max: int = 1) -> np.ndarray:
    """The band order parameter of each frame, ``B = (S_x - S_y) / (S_x + S_y)``: with
    ``n_max = 1`` (the default) ``S_x = S(2 pi / L, 0)`` and ``S_y = S(0, 2 pi / L)``, the smallest
    k along and across the shaking axis; with ``n_max > 1`` the largest ``S`` over ``n = 1 ..
    n_max`` on each axis (bands of any spacing down to ``L / n_max``). +1 for bands perpendicular
    to the shaking (stripes of constant x), -1 for stripes of constant y, 0 on average without
    order (then S_x and S_y are alike distributed)."""
    s = axis_spectrum(positions, L, n_max=n_max)
    return _order(s["k_along"], s["k_across"])


def band_spacing(positions, L: float, n_max: int = 8) -> np.ndarray:
    """The dominant band spacing of each frame, ``L / n*`` [sigma_g]: ``n*`` the ``n`` of the
    largest ``S(2 pi n / L, 0)`` over ``n = 1 .. n_max``, the smallest one at a tie (within 1e-9
    relative: sharp bands of spacing ``L / n`` weigh every harmonic ``n, 2n, ...`` alike)."""
    return _spacing(axis_spectrum(positions, L, n_max=n_max)["k_along"], L)


def _separations(x: np.ndarray, L: float) -> np.ndarray:
    """Minimum-image separations r_i - r_j of every pair i < j of each frame, (frames, pairs, 2)."""
    i, j = np.triu_indices(x.shape[1], k=1)
    r = x[:, i] - x[:, j]
    return r - L * np.round(r / L)


def pair_correlation(positions, L: float, r_max: float, dr: float = 0.25, n_alpha: int = 6) -> dict:
    """``g(r, alpha)`` of the intruders over the frames, alpha folded into [0, pi/2].

    The count of pairs with centre distance in ``[r, r + dr)`` and folded angle in
    ``[a, a + da)`` divided by what an ideal gas of the same N in the box gives there,
    ``frames * N (N - 1) / 2 * A / L^2`` with the folded bin's area ``A = 2 (r_2^2 - r_1^2) da``
    (four mirror images of a polar cell ``(r_2^2 - r_1^2) da / 2``). ``r_max`` at most ``L / 2``,
    where the minimum image covers the whole circle. Returns ``r_edges``, ``alpha_edges``, ``g``
    (n_r, n_alpha), ``counts`` and ``g_err``, the Poisson error ``g / sqrt(counts)`` (exact for an
    ideal gas; pairs of one frame are correlated in a dense system, so errors across realisations
    are the honest ones there).
    """
    if not 0 < r_max <= L / 2:
        raise ValueError(f"r_max = {r_max}: expected 0 < r_max <= L / 2 = {L / 2}")
    x = _frames(positions)
    nf, N = x.shape[:2]
    r = _separations(x, L).reshape(-1, 2)
    dist = np.hypot(r[:, 0], r[:, 1])
    alpha = np.arctan2(np.abs(r[:, 1]), np.abs(r[:, 0]))
    r_edges = np.arange(0.0, r_max + 0.5 * dr, dr)
    a_edges = np.linspace(0.0, 0.5 * math.pi, n_alpha + 1)
    counts, _, _ = np.histogram2d(dist, alpha, bins=[r_edges, a_edges])
    area = 2.0 * np.diff(r_edges ** 2)[:, None] * np.diff(a_edges)[None, :]
    ideal = nf * N * (N - 1) / 2 * area / L ** 2
    g = counts / ideal
    with np.errstate(divide="ignore", invalid="ignore"):
        g_err = np.where(counts > 0, g / np.sqrt(counts), np.nan)
    return {"r_edges": r_edges, "alpha_edges": a_edges, "g": g, "counts": counts.astype(np.int64), "g_err": g_err}


def _label_clusters(x: np.ndarray, L: float, contact: float) -> np.ndarray:
    """Cluster label of each of the N intruders of one frame (union-find over contacts)."""
    N = x.shape[0]
    parent = np.arange(N)

    def root(a):
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    i, j = np.triu_indices(N, k=1)
    r = x[i] - x[j]
    r -= L * np.round(r / L)
    for a, b in zip(i[(r ** 2).sum(axis=1) < contact ** 2], j[(r ** 2).sum(axis=1) < contact ** 2]):
        ra, rb = root(a), root(b)
        if ra != rb:
            parent[max(ra, rb)] = min(ra, rb)
    return np.array([root(a) for a in range(N)])


def _unwrapped(x: np.ndarray, L: float, contact: float) -> tuple[np.ndarray, tuple[bool, bool]]:
    """The positions of one cluster's members made contiguous across the periodic edges: each
    member placed at its minimum-image offset from a member already placed that it touches.
    Also whether the cluster wraps the box along e_x and along e_y: a contact between placed
    members whose placed separation differs from its minimum image by a box length closes a loop
    around the torus."""
    placed = np.zeros(len(x), dtype=bool)
    out = x.copy()
    placed[0] = True
    frontier = [0]
    wraps = np.zeros(2, dtype=bool)
    while frontier:
        a = frontier.pop()
        d = x - out[a]
        d -= L * np.round(d / L)
        touching = (d ** 2).sum(axis=1) < contact ** 2
        # 0 or a multiple of L, up to round-off, for every placed member a touches
        wraps |= (np.abs(out[placed & touching] - out[a] - d[placed & touching]) > 0.5 * L).any(axis=0)
        for b in np.flatnonzero(~placed & touching):
            out[b] = out[a] + d[b]
            placed[b] = True
            frontier.append(b)
    return out, (bool(wraps[0]), bool(wraps[1]))


def contact_clusters(positions, L: float, contact: float) -> list[dict]:
    """The contact clusters of each frame: intruders ``i, j`` with minimum-image distance below
    ``contact`` (e.g. 1.05 times the intruder diameter) are joined, transitively.

    Per frame a dict with ``sizes`` (one per cluster, descending), and for clusters of two or
    more: ``orientation``, the angle [rad] of the gyration tensor's major axis to the shaking axis
    folded into [0, pi/2], and ``anisotropy`` ``(l_1 - l_2) / (l_1 + l_2)`` of its eigenvalues
    (1 for a straight chain, 0 for an isotropic cluster). The gyration tensor of a cluster is
    ``G = (1/n) sum (r - r_c)(r - r_c)^T`` over its members, unwrapped across the periodic edges.
    A cluster that percolates (wraps the box) has no unique unwrapping; its orientation is that
    of the spanning tree's unwrapping. ``spans`` (clusters of two or more, shape (n, 2)): whether
    the cluster wraps the box along e_x and along e_y, i.e. is a connected path of contacts
    around the torus; a band perpendicular to the shaking that spans the box wraps along e_y.
    """
    out = []
    for x in _frames(positions):
        labels = _label_clusters(x, L, contact)
        members = [np.flatnonzero(labels == lab) for lab in np.unique(labels)]
        members.sort(key=len, reverse=True)
        orientation, anisotropy, spans = [], [], []
        for m in members:
            if len(m) < 2:
                continue
            y, wraps = _unwrapped(x[m], L, contact)
            spans.append(wraps)
            y -= y.mean(axis=0)
            w, v = np.linalg.eigh(y.T @ y / len(m))
            major = v[:, 1]
            orientation.append(math.atan2(abs(major[1]), abs(major[0])))
            anisotropy.append((w[1] - w[0]) / (w[1] + w[0]) if w.sum() > 0 else 0.0)
        out.append({"sizes": np.array([len(m) for m in members]), "orientation": np.array(orientation),
                    "anisotropy": np.array(anisotropy), "spans": np.array(spans, dtype=bool).reshape(-1, 2)})
    return out


def spanning(clusters: list[dict]) -> np.ndarray:
    """Per frame of :func:`contact_clusters`, whether some cluster wraps the box along e_x and
    whether some cluster wraps it along e_y: (frames, 2) booleans. A band perpendicular to the
    shaking that is one connected cluster across the whole box is ``[False, True]``; islands in a
    row, however aligned, are ``[False, False]``."""
    return np.array([c["spans"].any(axis=0) for c in clusters], dtype=bool).reshape(-1, 2)


def cluster_alignment(clusters: list[dict], min_size: int = 3) -> np.ndarray:
    """The orientational order of each frame's clusters against the shaking axis: the mean of
    ``cos 2 theta`` over its clusters of at least ``min_size`` intruders (theta the major axis's
    angle to e_x, :func:`contact_clusters`): +1 when every cluster lies along the shaking axis, -1
    when every one lies across it (the building block of bands perpendicular to the shaking), 0
    for no preference. NaN for a frame without such a cluster."""
    out = []
    for c in clusters:
        big = c["sizes"][c["sizes"] > 1] >= min_size  # orientation is listed for clusters of 2 or more
        out.append(float(np.mean(np.cos(2.0 * c["orientation"][big]))) if big.any() else math.nan)
    return np.array(out)


def size_distribution(clusters: list[dict], n_max: int | None = None) -> np.ndarray:
    """The number-weighted cluster size distribution over frames: entry ``s - 1`` is the fraction
    of intruders that belong to a cluster of ``s`` (sums to 1)."""
    sizes = np.concatenate([c["sizes"] for c in clusters])
    n_max = int(sizes.max()) if n_max is None else n_max
    counts = np.bincount(sizes, weights=sizes, minlength=n_max + 1)[1:n_max + 1]
    return counts / counts.sum()


def band_series(frames, L: float, n_max: int = 8) -> dict:
    """The band order parameters and the band spacing of every frame of every realisation:
    ``frames`` (R, T, N, 2) intruder positions gives ``{"B": (R, T), "B_max": (R, T),
    "spacing": (R, T)}`` (:func:`band_order` at the smallest k and up to ``n_max``,
    :func:`band_spacing`)."""
    x = np.asarray(frames, dtype=np.float64)
    if x.ndim != 4 or x.shape[-1] != 2:
        raise ValueError(f"frames of shape {x.shape}: expected (realisations, times, N, 2)")
    R, T = x.shape[:2]
    s = axis_spectrum(x.reshape(R * T, *x.shape[2:]), L, n_max)  # one spectrum for all three
    along, across = s["k_along"], s["k_across"]
    return {"B": _order(along[:, :1], across[:, :1]).reshape(R, T), "B_max": _order(along, across).reshape(R, T),
            "spacing": _spacing(along, L).reshape(R, T)}


def cluster_series(frames, L: float, contact: float, min_size: int = 3) -> dict:
    """The contact clusters' state in every frame of every realisation: ``frames`` (R, T, N, 2)
    gives ``{"alignment": (R, T), "mean_size": (R, T)}``, the clusters' alignment
    ``<cos 2 theta>`` over clusters of at least ``min_size`` (:func:`cluster_alignment`; +1 along
    the shaking, -1 across, NaN for a frame without such a cluster) and the intruder-weighted mean
    cluster size ``sum s^2 / sum s`` (1 when no intruder touches another, N for one cluster)."""
    x = np.asarray(frames, dtype=np.float64)
    if x.ndim != 4 or x.shape[-1] != 2:
        raise ValueError(f"frames of shape {x.shape}: expected (realisations, times, N, 2)")
    R, T = x.shape[:2]
    clusters = contact_clusters(x.reshape(R * T, *x.shape[2:]), L, contact)
    size = np.array([(c["sizes"] ** 2).sum() / c["sizes"].sum() for c in clusters], dtype=np.float64)
    return {"alignment": cluster_alignment(clusters, min_size).reshape(R, T), "mean_size": size.reshape(R, T)}


def growth(series, fraction: float = 1.0 / 3.0) -> dict:
    """Whether a time series (R, T), one row per realisation, still changes: the mean over the
    last ``fraction`` of the times minus that over the first, per realisation, averaged over the
    realisations with its standard error across them (each realisation one independent sample).
    Also the mean of the late part and its error. ``still_growing`` where the difference exceeds
    three standard errors."""
    y = np.asarray(series, dtype=np.float64)
    R, T = y.shape
    k = max(1, int(round(fraction * T)))
    if 2 * k > T:
        raise ValueError(f"{T} times: too few for an early and a late {fraction:.3g} apart")
    early, late = y[:, :k].mean(axis=1), y[:, -k:].mean(axis=1)
    ones = np.ones(R)
    diff, diff_err = realisation_mean_error(late - early, ones)
    mean, mean_err = realisation_mean_error(late, ones)
    return {"late": mean, "late_err": mean_err, "late_minus_early": diff, "late_minus_early_err": diff_err,
            "still_growing": bool(abs(diff) > 3.0 * diff_err), "realisations": R, "times_each": k}


def _exp(x: float) -> float:
    # e^x, infinite past float64's range (an extrapolation to a time beyond any run)
    return math.exp(x) if x < 709.0 else math.inf


def _law_fits(t: np.ndarray, y: np.ndarray, targets) -> dict:
    # least squares of the mean curve y(t) as ln y = ln A + alpha ln t and y = a + b ln t, and
    # the times each law reaches the targets (NaN where it never does: alpha <= 0 or b <= 0)
    lt = np.log(t)
    alpha, lnA = np.polyfit(lt, np.log(y), 1)
    b, a = np.polyfit(lt, y, 1)
    power = [_exp((math.log(x) - lnA) / alpha) if alpha > 0 else math.nan for x in targets]
    logarithm = [_exp((x - a) / b) if b > 0 else math.nan for x in targets]
    return {"alpha": alpha, "A": math.exp(lnA), "a": a, "b": b, "power_reach": power, "log_reach": logarithm}


def coarsening_law(times, series, t_min: float, targets=()) -> dict:
    """Fit the growth of a length: ``series`` (R, T), one row per realisation (e.g. the band
    spacing of :func:`band_series` [sigma_g]) at ``times`` (T,) [cycles], over the times
    ``>= t_min``, as a power law ``l = A t^alpha`` (least squares in ln l against ln t) and as a
    logarithm ``l = a + b ln t``, both fitted to the realisation mean. For each length of
    ``targets`` the time [cycles] at which each law reaches it (an extrapolation past the data
    where the target exceeds them; NaN where the law does not grow, infinite past 1e307).

    Errors (``*_err``): the jackknife over realisations, which keeps each realisation's times
    together, so their correlation does not shrink the error: ``sqrt((R - 1)/R sum (q_i - q)^2)``
    for each quantity q refitted without realisation i. The reach times' errors are on their
    logarithms (``ln_power_reach_err``, ``ln_log_reach_err``): extrapolations are skewed.
    """
    t = np.asarray(times, dtype=np.float64)
    y = np.asarray(series, dtype=np.float64)
    if y.ndim != 2 or y.shape[1] != t.shape[0]:
        raise ValueError(f"series of shape {y.shape} and {t.shape[0]} times: expected (realisations, times)")
    keep = t >= t_min
    if keep.sum() < 3 or np.any(t[keep] <= 0):
        raise ValueError(f"t_min = {t_min}: needs at least 3 positive times at or after it")
    t, y = t[keep], y[:, keep]
    R = y.shape[0]
    targets = [float(x) for x in targets]
    fit = _law_fits(t, y.mean(axis=0), targets)
    out = dict(fit, realisations=R, t_min=float(t[0]), t_max=float(t[-1]), targets=targets)
    if R < 3:
        return out
    jack = [_law_fits(t, np.delete(y, i, axis=0).mean(axis=0), targets) for i in range(R)]

    def spread(values):
        v = np.asarray(values, dtype=np.float64)
        return float(math.sqrt((R - 1) / R * np.sum((v - v.mean(axis=0)) ** 2))) if np.all(np.isfinite(v)) \
            else math.nan

    for key in ("alpha", "A", "a", "b"):
        out[f"{key}_err"] = spread([j[key] for j in jack])
    for law in ("power_reach", "log_reach"):
        out[f"ln_{law}_err"] = [spread([math.log(j[law][k]) if j[law][k] > 0 else math.nan for j in jack])
                                for k in range(len(targets))]
    return out
