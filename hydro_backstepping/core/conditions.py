"""What Theorem 1 assumes and promises, as numbers a trial can watch.

- Condition (27): PT < PP, PR < PS.  :func:`pressure_margin` is the distance of the nearest
  chamber pressure to PT or PS as a fraction of the span PS - PT (positive inside).
- Condition (59): gamma |z| <= 1.  :func:`spool_margin` is 1 - gamma |z| (positive inside).
  It is only sufficient: zeta (49) stays positive far beyond it (docs/paper.md).
- Eq. (58), corrected.  With the weighted V of (60), V-dot = -k1 r^2 - k2 c_f eta_f^2
  - k3 c_z eta_z^2 - k4 c_1 eta_1^2 <= -2 mu V with mu = min(k1/mL, k2, k3, k4), so
  V(t) <= V(0) exp(-2 mu t) and |r(t)| <= sqrt(2 V(0) / mL) exp(-mu t).  Integrating
  e-dot = -alpha e + r then bounds the tracking error by

      |e(t)| <= |e(0)| exp(-alpha t) + sqrt(2 V(0)/mL) (exp(-mu t) - exp(-alpha t)) / (alpha - mu),

  which is the exponential bound of (58) with the rate min(alpha, mu) and the constant set by
  ||Psi(0)|| through V(0).  As printed, (66) lacks the factor 1/2 in its exponent and (58)
  bounds |e(t)| by |e(0)| alone, which does not follow when r(0) != 0.
"""

import math

import numpy as np


def pressure_margin(model, piston_pressure, rod_pressure):
    """Return the margin of condition (27) as a fraction of PS - PT (negative: violated)."""
    span = model.supply_pressure - model.tank_pressure
    nearest = min(model.supply_pressure - piston_pressure, piston_pressure - model.tank_pressure,
                  model.supply_pressure - rod_pressure, rod_pressure - model.tank_pressure)
    return nearest / span


def spool_margin(model, spool_position):
    """Return 1 - gamma |z|, the margin of the sufficient condition (59) (negative: violated)."""
    return 1.0 - model.flow_smoothing * abs(spool_position)


def convergence_rate(model, gains):
    """Return mu = min(k1/mL, k2, k3, k4) [1/s], the decay rate of every backstepping error."""
    return min(gains.k1 / model.load_mass, gains.k2, gains.k3, gains.k4)


def tracking_error_rate(model, gains):
    """Return the rate [1/s] at which Theorem 1 makes |e| decay: min(alpha, mu)."""
    return min(gains.alpha, convergence_rate(model, gains))


def tracking_error_bound(model, gains, initial_error, initial_lyapunov, elapsed):
    """Bound on |e(t)| from (58) as corrected in the module docstring.

    Parameters
    ----------
    initial_error : float
        e(0) [m].
    initial_lyapunov : float
        V(0) [J], the weighted Lyapunov function (60) at the start.
    elapsed : float or numpy.ndarray
        t [s] since the start.
    """
    alpha, mu = gains.alpha, convergence_rate(model, gains)
    filtered_bound = math.sqrt(2.0 * initial_lyapunov / model.load_mass)
    decay_alpha = np.exp(-alpha * elapsed)
    if math.isclose(alpha, mu, rel_tol=1e-9):
        transfer = elapsed * decay_alpha
    else:
        transfer = (np.exp(-mu * elapsed) - decay_alpha) / (alpha - mu)
    return abs(initial_error) * decay_alpha + filtered_bound * transfer

