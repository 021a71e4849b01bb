"""The targets' velocity at the operator's stream rate, and the joint velocity it implies.

The loop's default feedforward velocity q̇_t is the backward difference of consecutive held joint
targets over the policy period (`controller.pd.target_velocity`): it is the mean velocity over
the last period, so it lags the motion by half a period, and held for another period it reaches
the PD law a whole period late (`controller.theory.zoh_delay`). The operator's stream runs
faster than the policy (120 Hz against 50 Hz) and carries its own capture times, so the velocity
of the mapped link targets can be read at the newest sample instead:

- :func:`polynomial_rate`: the derivative at the newest sample of a least-squares polynomial
  through the last few samples (degree 2 through 3 samples is exact for quadratic motion: no lag
  to first order, where a two-sample difference lags half a stream period);
- :func:`link_rates`: that for six link poses, linear velocities and world-frame angular
  velocities;
- :func:`joint_rates`: the joint velocity q̇ = J⁺ v that produces those link twists, a weighted,
  damped least-squares solve (the first-order solution of the differential IK the `ik` policy
  solves, with its task weights).

numpy only, no I/O; the Jacobians come from the caller (the loop reads them from MuJoCo).
"""

from __future__ import annotations

import numpy as np

from controller.errors import ParameterError, ShapeError
from controller.quaternion import quat_conjugate, quat_mul, quat_to_rotvec

__all__ = ["joint_rates", "link_rates", "polynomial_rate"]


def polynomial_rate(times_s, values, degree: int = 2) -> np.ndarray:
    """Derivative at the newest sample of the least-squares polynomial through the samples.

    Args:
        times_s: (n,) sample times [s], strictly increasing, any spacing.
        values: (n, ...) samples; the derivative has the trailing shape.
        degree: Polynomial degree, 1 or more; lowered to n - 1 when there are fewer samples.
            Degree 1 through 2 samples is the two-point difference (lag: half the spacing);
            degree 2 through 3 is exact for any quadratic.

    Returns:
        d values / dt at ``times_s[-1]``, shape ``values.shape[1:]`` [unit of values per s].

    Raises:
        ShapeError: Fewer than 2 samples, or times and values of different lengths.
        ParameterError: Times not strictly increasing, or degree below 1.
    """
    t = np.asarray(times_s, dtype=float)
    y = np.asarray(values, dtype=float)
    if t.ndim != 1 or t.size < 2 or y.shape[:1] != t.shape:
        raise ShapeError(f"polynomial_rate needs n >= 2 times (n,) and values (n, ...), got "
                         f"{t.shape} and {y.shape}")
    if degree < 1:
        raise ParameterError(f"degree must be at least 1, got {degree}")
    if not np.all(np.diff(t) > 0.0):
        raise ParameterError("sample times must be strictly increasing")
    degree = min(degree, t.size - 1)
    # Centred on the newest sample and scaled by the span, so the fit is well conditioned and
    # the derivative at the newest sample is simply the linear coefficient.
    span = t[-1] - t[0]
    x = (t - t[-1]) / span
    vander = np.vander(x, degree + 1, increasing=True)  # (n, degree + 1): 1, x, x², ...
    flat = y.reshape(t.size, -1)
    coefficients, *_ = np.linalg.lstsq(vander, flat, rcond=None)
    return (coefficients[1] / span).reshape(y.shape[1:])


def link_rates(times_s, positions, quats, degree: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Linear and angular velocities of link poses at the newest sample.

    The angular velocity is the world-frame ω of ``q(t) = exp(ω t) q(t0)``: each sample's
    rotation relative to the newest, ``log(q_i q_newest⁻¹)``, is fitted like a position (exact
    for a constant ω, since those rotation vectors are then ω (t_i − t_newest)).

    Args:
        times_s: (n,) sample times [s], strictly increasing.
        positions: (n, k, 3) link positions [m].
        quats: (n, k, 4) link orientations (w, x, y, z), unit.
        degree: As for :func:`polynomial_rate`.

    Returns:
        (k, 3) linear velocities [m/s] and (k, 3) world-frame angular velocities [rad/s].
    """
    positions = np.asarray(positions, dtype=float)
    quats = np.asarray(quats, dtype=float)
    if positions.ndim != 3 or positions.shape[-1] != 3 or quats.shape != (*positions.shape[:2], 4):
        raise ShapeError(f"link_rates needs positions (n, k, 3) and quats (n, k, 4), got "
                         f"{positions.shape} and {quats.shape}")
    relative = quat_mul(quats, quat_conjugate(quats[-1])[None])
    # q and -q are one rotation: take the short way round, so the log stays near zero.
    relative = np.where(relative[..., :1] < 0.0, -relative, relative)
    return (polynomial_rate(times_s, positions, degree),
            polynomial_rate(times_s, quat_to_rotvec(relative), degree))


def joint_rates(jacobians, linear, angular, weights, damping: float = 1e-4) -> np.ndarray:
    """Generalised velocity q̇ whose link twists best match the given ones: q̇ = J⁺ v.

    Minimises ``Σ_i ||w_p,i (J_p,i q̇ − v_i)||² + ||w_r,i (J_r,i q̇ − ω_i)||² + damping ||q̇||²``
    (a weighted, damped least-squares pseudo-inverse). With zero damping and a J of full column
    rank it recovers any q̇ exactly from ``v = J q̇``.

    Args:
        jacobians: (k, 6, nv) per link: rows 0-2 the linear velocity of its origin, rows 3-5 its
            world-frame angular velocity, per unit of each generalised velocity (MuJoCo's
            ``mj_jacBody`` jacp over jacr).
        linear: (k, 3) the links' linear velocities [m/s].
        angular: (k, 3) their world-frame angular velocities [rad/s].
        weights: (k, 2) per link (position, orientation) weights, >= 0 (0 leaves a task out).
        damping: Levenberg-Marquardt damping, >= 0 [(weight·m/s)² per (unit of q̇)²].

    Returns:
        (nv,) generalised velocity [rad/s for hinges, the Jacobian's units otherwise].
    """
    jac = np.asarray(jacobians, dtype=float)
    w = np.asarray(weights, dtype=float)
    k = jac.shape[0]
    if jac.ndim != 3 or jac.shape[1] != 6 or w.shape != (k, 2):
        raise ShapeError(f"joint_rates needs jacobians (k, 6, nv) and weights (k, 2), got "
                         f"{jac.shape} and {w.shape}")
    if np.any(w < 0.0) or damping < 0.0:
        raise ParameterError("weights and damping must be non-negative")
    twist = np.concatenate([np.asarray(linear, float), np.asarray(angular, float)], axis=1)
    row_weight = np.repeat(w, 3, axis=1)  # (k, 6): position weight x3, orientation x3
    a = (row_weight[..., None] * jac).reshape(6 * k, -1)
    b = (row_weight * twist).reshape(6 * k)
    normal = a.T @ a + damping * np.eye(a.shape[1])
    return np.linalg.solve(normal, a.T @ b)
