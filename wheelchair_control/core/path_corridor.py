"""
The path as a corridor: which points of a path a reference must keep, and how far it strays.

A path's reference (:mod:`wheelchair_control.core.path_reference`) must keep its C point within
``tolerance_m`` of the path's polyline.  Two helpers serve it:

- :func:`simplify` picks the points a spline goes through: the points a Ramer-Douglas-Peucker
  simplification to :data:`SIMPLIFY_FRACTION` of the tolerance keeps (the corners, and enough
  points on a curve that the polyline through them stays that close to the path), and between
  them the points at least ``min_spacing_m`` apart (a planner's grid thinned out, as before
  the corridor).
- :func:`interval_excess` measures, for each interval between two kept points, the largest
  distance from the polyline of samples of a curve on that interval; the polyline looked at
  is the path's from the kept point before the interval to the one after it, so the figure
  is an upper bound of the distance to the whole polyline.

Units: metres; angles in radians.  Plain numpy, no ROS.
"""

from __future__ import annotations

import math

import numpy as np

#: The simplification keeps the polyline through the kept points within this fraction of the
#: tolerance of the path [-]: the rest is left for the spline's rounding.
SIMPLIFY_FRACTION = 0.5


def segment_distance(a_xy: np.ndarray, b_xy: np.ndarray, query_xy: np.ndarray) -> np.ndarray:
    """
    Return the distance [m] of each query point to the segment from ``a_xy`` to ``b_xy``.

    ``a_xy``, ``b_xy``: shape (2,); ``query_xy``: shape (M, 2); returns shape (M,).
    """
    ab = b_xy - a_xy
    ap = query_xy - a_xy
    length2 = float(ab @ ab)
    if length2 <= 0.0:
        return np.hypot(ap[:, 0], ap[:, 1])
    f = np.clip(ap @ ab / length2, 0.0, 1.0)
    d = ap - f[:, None] * ab[None, :]
    return np.hypot(d[:, 0], d[:, 1])


def rdp_indices(points_xy: np.ndarray, epsilon_m: float) -> np.ndarray:
    """
    Return the indices of the points a Ramer-Douglas-Peucker simplification keeps.

    Every point of ``points_xy`` (shape (N, 2), N >= 2) lies within ``epsilon_m`` [m] of the
    polyline through the kept ones (distances to segments, so a path that doubles back keeps
    its turning point).  The first and the last point are always kept; sorted, shape (K,).
    """
    pts = np.asarray(points_xy, dtype=float)
    n = len(pts)
    keep = np.zeros(n, dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, n - 1)]
    while stack:
        first, last = stack.pop()
        if last - first < 2:
            continue
        d = segment_distance(pts[first], pts[last], pts[first + 1:last])
        i = int(np.argmax(d))
        if d[i] > epsilon_m:
            mid = first + 1 + i
            keep[mid] = True
            stack.append((first, mid))
            stack.append((mid, last))
    return np.nonzero(keep)[0]


def simplify(points_xy: np.ndarray, tolerance_m: float, min_spacing_m: float) -> np.ndarray:
    """
    Return the indices of the points a path's spline goes through (module docstring).

    Parameters
    ----------
    points_xy:
        Shape (N, 2), N >= 2: the path's points [m], no two consecutive ones equal.
    tolerance_m:
        The path's tolerance [m]; the simplification keeps the polyline through the
        essential points within :data:`SIMPLIFY_FRACTION` of it.
    min_spacing_m:
        Between two essential points, the others are kept when at least this far [m] from
        the previous kept point and half as far from the next essential one.

    Returns
    -------
    numpy.ndarray
        Sorted indices, the first and the last point included.

    """
    pts = np.asarray(points_xy, dtype=float)
    essential = np.zeros(len(pts), dtype=bool)
    essential[rdp_indices(pts, SIMPLIFY_FRACTION * tolerance_m)] = True
    xy = pts.tolist()  # plain floats: the same arithmetic, without numpy's cost per point
    # the next essential point at or after each index
    next_essential = np.minimum.accumulate(
        np.where(essential, np.arange(len(pts)), len(pts))[::-1])[::-1]
    kept = [0]
    kx, ky = xy[0]
    for i in range(1, len(xy)):
        x, y = xy[i]
        if not essential[i]:
            ex, ey = xy[int(next_essential[i])]
            if (math.hypot(x - kx, y - ky) < min_spacing_m
                    or math.hypot(ex - x, ey - y) < 0.5 * min_spacing_m):
                continue
        kept.append(i)
        kx, ky = x, y
    return np.array(kept, dtype=int)


def turning_angles(points_xy: np.ndarray) -> np.ndarray:
    """
    Return how much the polyline through ``points_xy`` turns at each point [rad], in [0, pi].

    Shape (N,) for ``points_xy`` of shape (N, 2); 0 at the first and the last point.
    """
    pts = np.asarray(points_xy, dtype=float)
    out = np.zeros(len(pts))
    if len(pts) < 3:
        return out
    chords = np.diff(pts, axis=0)
    heading = np.arctan2(chords[:, 1], chords[:, 0])
    turn = np.diff(heading)
    out[1:-1] = np.abs((turn + math.pi) % (2.0 * math.pi) - math.pi)
    return out


def interval_excess(samples_xy: np.ndarray, sample_interval: np.ndarray, points_xy: np.ndarray,
                    kept: np.ndarray) -> np.ndarray:
    """
    Return the largest distance [m] of the samples on each kept interval from the path.

    Parameters
    ----------
    samples_xy:
        Shape (M, 2): points of a curve through the kept points [m].
    sample_interval:
        Shape (M,): the interval of each sample, ``j`` between ``kept[j]`` and ``kept[j + 1]``.
    points_xy:
        Shape (N, 2): the path [m].
    kept:
        Shape (K,): sorted indices into ``points_xy`` of the points the curve goes through.

    Returns
    -------
    numpy.ndarray
        Shape (K - 1,): per interval, the largest distance from the path's polyline between
        ``kept[j - 1]`` and ``kept[j + 2]`` (clipped to the ends); 0 for an interval without
        samples.

    """
    pts = np.asarray(points_xy, dtype=float)
    samples = np.asarray(samples_xy, dtype=float)
    intervals = np.asarray(sample_interval, dtype=int)
    count = len(kept) - 1
    excess = np.zeros(max(count, 0))
    order = np.argsort(intervals, kind='stable')
    bounds = np.searchsorted(intervals[order], np.arange(count + 1))
    for j in range(count):
        chosen = order[bounds[j]:bounds[j + 1]]
        if len(chosen) == 0:
            continue
        lo = int(kept[max(j - 1, 0)])
        hi = int(kept[min(j + 2, count)])
        excess[j] = float(np.max(polyline_distance(pts[lo:hi + 1], samples[chosen])))
    return excess


def polyline_distance(points_xy: np.ndarray, query_xy: np.ndarray) -> np.ndarray:
    """
    Return the distance [m] of each query point to the polyline through ``points_xy``.

    ``points_xy``: shape (N, 2), N >= 1; ``query_xy``: shape (M, 2); returns shape (M,).
    Memory in proportion to M N: for a window of a path, not a whole long one.
    """
    pts = np.asarray(points_xy, dtype=float).reshape(-1, 2)
    q = np.asarray(query_xy, dtype=float).reshape(-1, 2)
    if len(pts) == 1:
        return np.hypot(*(q - pts[0]).T)
    a = pts[:-1][None, :, :]
    ab = (pts[1:] - pts[:-1])[None, :, :]
    ap = q[:, None, :] - a
    length2 = np.maximum(np.sum(ab * ab, axis=2), 1e-300)
    s = np.clip(np.sum(ap * ab, axis=2) / length2, 0.0, 1.0)
    d = ap - s[:, :, None] * ab
    return np.sqrt(np.min(np.sum(d * d, axis=2), axis=1))


__all__ = ['SIMPLIFY_FRACTION', 'interval_excess', 'polyline_distance', 'rdp_indices',
           'segment_distance', 'simplify', 'turning_angles']
