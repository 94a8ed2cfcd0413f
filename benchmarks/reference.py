"""Reference cases the optimizer is measured against (benchmark code, not product code).

- uniform_slow: the largest constant feed whose predicted contour error stays within the
  limit (the thesis's "slow uniform" case), with a jerk-limited start and stop.
- time_optimal_bound: the time-optimal profile under the velocity and acceleration limits
  (tangential and every axis) plus the contour-implied velocity cap, by a forward/backward
  pass over g = f^2 on the optimizer's grid (TOPP by numerical integration). Jerk and the
  dynamic part of the contour error can only add to it, so it is a lower bound.
"""
from __future__ import annotations

import numpy as np

from feedopt.feed import constant_feed_law
from feedopt.optimize import Problem
from feedopt.start import contour_feed_cap


def uniform_slow(prob: Problem) -> tuple[float, float]:
    """(feed mm/s, cycle time s) of the largest uniform feed meeting the contour limits."""
    m = prob.machine
    cap = velocity_cap_contour_only(prob)
    F = min(m.tangential.vmax, float(cap.min()))
    law = constant_feed_law(prob.path.length_mm, F, m.tangential.amax, m.tangential.jmax, m.servo_period_s)
    return F, law.duration_s


def velocity_cap_contour_only(prob: Problem) -> np.ndarray:
    """Pointwise largest constant feed with predicted contour errors within the limits."""
    return contour_feed_cap(prob, np.full(prob.geom.s.shape, prob.machine.tangential.vmax))


def time_optimal_bound(prob: Problem) -> float:
    """Cycle time of the TOPP profile under velocity + acceleration limits + contour cap [s]."""
    g, m = prob.geom, prob.machine
    s = g.s
    ds = np.diff(s)
    vcap = np.minimum(velocity_cap_contour_only(prob), g.feed_cap_mm_s)
    with np.errstate(divide="ignore"):
        vcap = np.minimum(vcap, np.min(m.limit_array("vmax") / np.abs(g.q1), axis=1))
        # the curvature part of the acceleration alone already caps the feed
        vcap = np.minimum(vcap, np.sqrt(np.min(m.limit_array("amax") / np.abs(g.q2), axis=1)))
    gcap = vcap ** 2
    amax = np.append(m.limit_array("amax"), m.tangential.amax)
    q1 = np.column_stack([g.q1, np.ones_like(s)])
    q2 = np.column_stack([g.q2, np.zeros_like(s)])

    def step(gi, i, j, d):
        # largest g_j reachable from g_i over distance d: |q2 g_i + q1 (g_j - g_i)/(2d)| <= a
        a1, a2 = q1[i], q2[i]
        with np.errstate(divide="ignore", invalid="ignore"):
            up = np.where(a1 > 0, gi + 2 * d * (amax - a2 * gi) / a1,
                          np.where(a1 < 0, gi + 2 * d * (-amax - a2 * gi) / a1, np.inf))
        return max(0.0, min(gcap[j], float(np.min(up))))

    n = s.size
    fwd = np.empty(n)
    fwd[0] = 0.0
    for i in range(n - 1):
        fwd[i + 1] = step(fwd[i], i, i + 1, ds[i])
    bwd = np.empty(n)
    bwd[-1] = 0.0
    q1 = -q1  # moving backwards flips the sign of ds
    for i in range(n - 1, 0, -1):
        bwd[i - 1] = step(bwd[i], i, i - 1, ds[i - 1])
    gg = np.minimum(fwd, bwd)
    f = np.sqrt(np.maximum(gg, 0.0))
    mid = f[1:] + f[:-1]
    return float(np.sum(2 * ds / np.maximum(mid, 1e-300)))
