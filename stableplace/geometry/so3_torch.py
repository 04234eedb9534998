"""Batched rotation operations in torch (any leading batch shape, CPU or CUDA, differentiable).

The torch counterpart of :mod:`stableplace.geometry.rotations`, with the same conventions:
rotation matrices map the object frame to the world, the world's z axis points up, gravity is
−z, and the object-frame gravity direction of a rotation R is u = Rᵀ·(0, 0, −1) (docs/concepts.md).

Contents:

* the continuous 6D representation of Zhou et al. 2019 (:func:`sixd_to_matrix`,
  :func:`matrix_to_sixd`);
* the geodesic distance of paper Eq. (1) and its tenth-order polynomial surrogate of Eq. (2)
  (:data:`GEODESIC_POLY_COEFFS`, :func:`geodesic_polynomial`, :func:`fit_geodesic_polynomial`);
* the shortest-arc rotation between two directions (:func:`shortest_arc_rotation`);
* the yaw-invariant distance between placements, the angle between gravity directions
  (:func:`yaw_invariant_distance`), and a smooth surrogate of it.
"""

from __future__ import annotations

import numpy as np
import torch
from numpy.polynomial import chebyshev, polynomial

# ----------------------------------------------------------------------------------------------
# Continuous 6D representation (Zhou et al. 2019)
# ----------------------------------------------------------------------------------------------


def sixd_to_matrix(sixd: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) from the continuous 6D representation (..., 6).

    Zhou et al. 2019, "On the continuity of rotation representations in neural networks":
    the 6 numbers are two 3-vectors a1 = x[..., :3] and a2 = x[..., 3:]; Gram–Schmidt gives
    b1 = a1/|a1|, b2 = the normalised part of a2 orthogonal to b1, b3 = b1 × b2.
    Here b1, b2, b3 are the COLUMNS of R (so a1, a2 are the directions of R's first two
    columns, i.e. where R sends the object's x and y axes). Some implementations (e.g.
    PyTorch3D) use rows instead; :func:`matrix_to_sixd` is the inverse of this convention.

    The map is smooth wherever a1 ≠ 0 and a2 is not parallel to a1; the tiny epsilon of
    the normalisations only keeps degenerate inputs finite.
    """
    first = torch.nn.functional.normalize(sixd[..., 0:3], dim=-1, eps=1e-12)
    raw_second = sixd[..., 3:6]
    second = raw_second - (first * raw_second).sum(dim=-1, keepdim=True) * first
    second = torch.nn.functional.normalize(second, dim=-1, eps=1e-12)
    third = torch.linalg.cross(first, second, dim=-1)
    return torch.stack((first, second, third), dim=-1)


def matrix_to_sixd(rotation: torch.Tensor) -> torch.Tensor:
    """The 6D representation (..., 6) of rotation matrices (..., 3, 3): their first two columns.

    Inverse of :func:`sixd_to_matrix` for proper rotations.
    """
    return torch.cat((rotation[..., :, 0], rotation[..., :, 1]), dim=-1)


# ----------------------------------------------------------------------------------------------
# Geodesic distance, Eq. (1)
# ----------------------------------------------------------------------------------------------


def relative_trace(rotation_a: torch.Tensor, rotation_b: torch.Tensor) -> torch.Tensor:
    """tr(R_a R_bᵀ) for (..., 3, 3) inputs that broadcast, shape (...).

    tr(A Bᵀ) = Σ_ij A_ij B_ij, so no matrix product is formed. For rotations
    R_b⁻¹ = R_bᵀ, which makes this the trace of paper Eq. (1) and (2), in [−1, 3].
    """
    return (rotation_a * rotation_b).sum(dim=(-2, -1))


def geodesic_distance(rotation_a: torch.Tensor, rotation_b: torch.Tensor) -> torch.Tensor:
    """Angle in radians of R_a R_bᵀ, paper Eq. (1): arccos((tr(R_a R_bᵀ) − 1)/2), shape (...).

    The cosine is clamped to [−1, 1] because rounding can push the trace slightly outside
    [−1, 3]. Not differentiable at identity (nor at half turns): d/dt arccos is infinite at
    ±1, so gradients there are inf/NaN. Use it for evaluation; train with
    :func:`geodesic_polynomial` (Eq. 2).
    """
    cosine = (relative_trace(rotation_a, rotation_b) - 1.0) / 2.0
    return torch.arccos(torch.clamp(cosine, -1.0, 1.0))


# ----------------------------------------------------------------------------------------------
# Polynomial surrogate of the geodesic distance, Eq. (2)
# ----------------------------------------------------------------------------------------------

GEODESIC_POLY_COEFFS: tuple[float, ...] = (
    -0.6962275768972033,
    -0.024945101284607765,
    -0.07703154307452836,
    -0.06932474175659142,
    0.09002677462737985,
    0.06826060494788799,
    -0.10488087046500055,
    0.019966444869778194,
    0.010268543941320443,
    -0.00302139661176671,
)
"""Coefficients a_0 … a_9 (power basis in t) of paper Eq. (2):

    d̃(t) = (t − 3) · Σ_{i=0}^{9} a_i t^i  ≈  arccos((t − 1)/2),   t = tr(R_g R_Tᵀ) ∈ [−1, 3].

Produced by ``fit_geodesic_polynomial()`` (float64 least squares, see there); the paper does
not print its coefficients. Properties, checked by the tests:

* d̃(3) = 0 exactly, and d̃'(3) = Σ a_i 3^i ≈ −4.346 is finite, so the loss has a finite
  gradient at identity (arccos has an infinite one);
* d̃ is strictly decreasing on [−1, 3], hence positive for t < 3 and monotone in the angle,
  so the nearest rotation under d̃ is the nearest under Eq. (1);
* maximum absolute error over t ∈ [−1, 3]: 0.06647072545886 rad = 3.8085°
  (:data:`GEODESIC_POLY_MAX_ERROR`), at t = −1 (a half turn: d̃ = 176.19° instead of 180°).

Where the error lives: arccos((t − 1)/2) has square-root singularities at both ends
of [−1, 3] (θ ≈ sqrt(3 − t) near identity, π − θ ≈ sqrt(t + 1) near a half turn), which no
polynomial follows. Near identity the factor (t − 3) makes d̃ ≈ 4.35·(3 − t) ≈ 4.35·θ², a
quadratic bowl rather than a cone; this is the paper's trade (finite gradient at identity).
The absolute error is about 0.9° at θ = 1°, 1.7° at 2°, 3.2° at 5° and at 10° (at most
3.5°, near 7.4°, for θ < 20°), at most 1.4° for θ ∈ [20°, 170°], then grows to 3.8° at
180°. Relative to θ the error is large for small angles (d̃ ≈ 0.08° at θ = 1°). A minimax
fit would lower the maximum to about 2.6°; plain least squares is kept because it is what
the paper describes and its optimum is unique and reproducible.
"""

GEODESIC_POLY_MAX_ERROR: float = 0.06647072545886434
"""Maximum over t ∈ [−1, 3] of |d̃(t) − arccos((t − 1)/2)| for :data:`GEODESIC_POLY_COEFFS`,
in radians (3.8085°); see :func:`geodesic_polynomial_max_error`."""


def fit_geodesic_polynomial(samples: int = 200001) -> np.ndarray:
    """Least-squares coefficients a_0 … a_9 of paper Eq. (2), float64, power basis in t.

    The model is d̃(t) = (t − 3)·q(t) with q of degree 9, fitted to arccos((t − 1)/2).

    * Samples are uniform in the rotation angle θ ∈ [0, π] (t = 1 + 2 cos θ), so every angle
      counts equally. In t this is the Chebyshev weight 1/sqrt((3 − t)(t + 1)): it leans on both
      singular ends, which keeps the worst error lower than uniform-in-t samples do (3.8° vs
      5.9°, at t = −1) while the error stays ≤ 1.4° for θ ∈ [20°, 170°].
    * For conditioning, q is expanded in Chebyshev polynomials of s = (t − 1)/2 ∈ [−1, 1] and
      only then converted to the power basis in t that Eq. (2) is written in.

    Args:
        samples: number of angles on the uniform grid over [0, π].

    Returns:
        (10,) array, a_i multiplying t^i.
    """
    angles = np.linspace(0.0, np.pi, samples)
    traces = 1.0 + 2.0 * np.cos(angles)
    scaled = (traces - 1.0) / 2.0
    design = chebyshev.chebvander(scaled, 9) * (traces - 3.0)[:, None]
    cheb_coeffs, *_ = np.linalg.lstsq(design, angles, rcond=None)
    return _scaled_power_to_trace_power(chebyshev.cheb2poly(cheb_coeffs))


def _scaled_power_to_trace_power(coeffs_in_scaled: np.ndarray) -> np.ndarray:
    """Re-expand Σ c_k s^k with s = (t − 1)/2 as Σ a_i t^i."""
    scaled_in_trace = np.array([-0.5, 0.5])  # s = −1/2 + t/2
    result = np.zeros(len(coeffs_in_scaled))
    for power, coeff in enumerate(coeffs_in_scaled):
        term = polynomial.polypow(scaled_in_trace, power)
        result[: len(term)] += coeff * term
    return result


def geodesic_polynomial_max_error(coeffs=GEODESIC_POLY_COEFFS, samples: int = 2000001) -> float:
    """max of |d̃(t) − arccos((t − 1)/2)| over a uniform grid of t ∈ [−1, 3], end points included.

    float64 NumPy; the maximum of the shipped coefficients sits at the end point t = −1, so the
    grid value is the true maximum.
    """
    traces = np.linspace(-1.0, 3.0, samples)
    inner = np.zeros_like(traces)
    for coeff in reversed(tuple(coeffs)):
        inner = inner * traces + coeff
    approx = (traces - 3.0) * inner
    exact = np.arccos(np.clip((traces - 1.0) / 2.0, -1.0, 1.0))
    return float(np.max(np.abs(approx - exact)))


def geodesic_polynomial(trace: torch.Tensor, coeffs=GEODESIC_POLY_COEFFS) -> torch.Tensor:
    """d̃ of paper Eq. (2) at traces t = tr(R_g R_Tᵀ), same shape as ``trace``.

    Horner's scheme on Σ a_i t^i, times (t − 3). The trace is clamped to [−1, 3] first:
    rounding can push tr(R Rᵀ) a hair above 3, where the polynomial would turn negative. The
    clamp passes gradients at its bounds, so the gradient at identity stays the finite
    d̃'(3) = Σ a_i 3^i.
    """
    trace = torch.clamp(trace, -1.0, 3.0)
    inner = torch.zeros_like(trace)
    for coeff in reversed(tuple(coeffs)):
        inner = inner * trace + coeff
    return (trace - 3.0) * inner


def geodesic_polynomial_distance(rotation_a: torch.Tensor,
                                  rotation_b: torch.Tensor) -> torch.Tensor:
    """d̃_geo(R_a, R_b) of paper Eq. (2) for (..., 3, 3) rotations that broadcast, shape (...)."""
    return geodesic_polynomial(relative_trace(rotation_a, rotation_b))


# ----------------------------------------------------------------------------------------------
# Shortest-arc rotation
# ----------------------------------------------------------------------------------------------


def skew_matrix(vector: torch.Tensor) -> torch.Tensor:
    """[v]×, the (..., 3, 3) matrix with [v]× w = v × w, for (..., 3) vectors."""
    x, y, z = vector.unbind(dim=-1)
    zero = torch.zeros_like(x)
    rows = (
        torch.stack((zero, -z, y), dim=-1),
        torch.stack((z, zero, -x), dim=-1),
        torch.stack((-y, x, zero), dim=-1),
    )
    return torch.stack(rows, dim=-2)


def perpendicular_axis(direction: torch.Tensor) -> torch.Tensor:
    """A deterministic unit vector perpendicular to each (..., 3) unit ``direction``.

    Crosses it with the basis axis of its smallest |component| (ties: the first), as
    ``rotations.shortest_arc`` does, so the NumPy and torch half turns agree.
    """
    smallest = torch.argmin(direction.abs(), dim=-1)
    helper = torch.nn.functional.one_hot(smallest, 3).to(direction.dtype)
    return torch.nn.functional.normalize(torch.linalg.cross(direction, helper, dim=-1), dim=-1)


def shortest_arc_rotation(source: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Rotation of least angle taking direction ``source`` to direction ``target``.

    Args:
        source, target: (..., 3) non-zero vectors (normalised here), broadcasting.

    Returns:
        (..., 3, 3) rotations R with R·ŝ = t̂, about the axis ŝ × t̂.

    Two formulas, chosen per element by the cosine c = ŝ·t̂, so that neither divides by
    something near zero:

    * c > 0: R = I + [v]× + [v]×²/(1 + c) with v = ŝ × t̂ (Rodrigues without normalising v,
      smooth through the parallel case, where it gives exactly I);
    * c ≤ 0: R = I + sin θ [n]× + (1 − cos θ)[n]×² with θ = atan2(|v|, c) and n = v/|v|,
      made exactly perpendicular to ŝ first, which keeps R·ŝ = t̂ accurate when v is tiny;
      antiparallel inputs (|v| within 16 ulps of 0, i.e. rounding noise) use the deterministic
      axis of :func:`perpendicular_axis`, a half turn (the least-angle rotation is not unique
      there), the same as ``rotations.shortest_arc``; R·ŝ then misses t̂ by at most those
      16 ulps (3.6e-15 in float64, 1.9e-6 in float32).
    """
    source, target = torch.broadcast_tensors(source, target)
    source = torch.nn.functional.normalize(source, dim=-1, eps=1e-12)
    target = torch.nn.functional.normalize(target, dim=-1, eps=1e-12)
    cross = torch.linalg.cross(source, target, dim=-1)
    cosine = (source * target).sum(dim=-1)
    identity = torch.eye(3, dtype=source.dtype, device=source.device).expand(cross.shape + (3,))

    near = _near_parallel_rotation(cross, cosine, identity)
    far = _far_rotation(source, cross, cosine, identity)
    return torch.where((cosine > 0.0)[..., None, None], near, far)


def _near_parallel_rotation(cross, cosine, identity):
    """I + [v]× + [v]×²/(1 + c); the denominator is guarded where the other branch is used."""
    skew = skew_matrix(cross)
    denominator = torch.where(cosine > 0.0, 1.0 + cosine, torch.ones_like(cosine))
    return identity + skew + (skew @ skew) / denominator[..., None, None]


def _far_rotation(source, cross, cosine, identity):
    """Axis–angle form for obtuse angles, with a fixed axis for exact half turns."""
    # Removing the component along the source cancels rounding in the cross product.
    axis = cross - (cross * source).sum(dim=-1, keepdim=True) * source
    axis_norm = torch.linalg.vector_norm(axis, dim=-1, keepdim=True)
    # Below a few ulps the cross product of unit vectors is rounding noise, not an axis.
    degenerate = axis_norm <= 16.0 * torch.finfo(source.dtype).eps
    safe_norm = torch.where(degenerate, torch.ones_like(axis_norm), axis_norm)
    axis = torch.where(degenerate, perpendicular_axis(source), axis / safe_norm)
    angle = torch.atan2(torch.linalg.vector_norm(cross, dim=-1), cosine)
    skew = skew_matrix(axis)
    sin = torch.sin(angle)[..., None, None]
    one_minus_cos = (1.0 - torch.cos(angle))[..., None, None]
    return identity + sin * skew + one_minus_cos * (skew @ skew)


# ----------------------------------------------------------------------------------------------
# Yaw-invariant distance between placements (docs/concepts.md)
# ----------------------------------------------------------------------------------------------


def gravity_direction(rotation: torch.Tensor) -> torch.Tensor:
    """Object-frame gravity direction u = Rᵀ·(0, 0, −1) of (..., 3, 3) rotations, (..., 3).

    That is minus the third row of R. It names the placement type (docs/concepts.md).
    """
    return -rotation[..., 2, :]


def yaw_invariant_distance(rotation_a: torch.Tensor, rotation_b: torch.Tensor) -> torch.Tensor:
    """Angle (radians) between the gravity directions of R_a and R_b, shape (...).

    Equals min over yaw θ of d_geo(R_z(θ)·R_a, R_b) (docs/concepts.md), i.e. the geodesic distance
    once rotations about world z are ignored. atan2 of |u_a × u_b| and u_a·u_b is used for
    accuracy at small angles; like Eq. (1) it is not differentiable where the angle is 0. For
    training use :func:`yaw_invariant_cosine_distance`.
    """
    gravity_a, gravity_b = torch.broadcast_tensors(gravity_direction(rotation_a),
                                                   gravity_direction(rotation_b))
    sine = torch.linalg.vector_norm(torch.linalg.cross(gravity_a, gravity_b, dim=-1), dim=-1)
    cosine = (gravity_a * gravity_b).sum(dim=-1)
    return torch.atan2(sine, cosine)


def yaw_invariant_cosine_distance(rotation_a: torch.Tensor,
                                  rotation_b: torch.Tensor) -> torch.Tensor:
    """1 − cos of :func:`yaw_invariant_distance`, i.e. 1 − u_a·u_b ∈ [0, 2], shape (...).

    Smooth everywhere (gradient zero at equal gravity directions), zero exactly when the two
    placements are the same type, and monotone in the angle, so a Chamfer min picks the same
    neighbour as with the angle itself.
    """
    return 1.0 - (gravity_direction(rotation_a) * gravity_direction(rotation_b)).sum(dim=-1)
