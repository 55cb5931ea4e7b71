"""SO(3) / SE(3) exponential and logarithm maps, rotation-vector conversions.

Batch-first torch functions with arbitrary leading dims; dtype and device come from the inputs.
Conventions:

- A rotation vector ``omega (..., 3)`` has angle ``theta = |omega|`` (radians) about the axis
  ``omega / theta``; ``so3_exp(omega)`` is Rodrigues' formula.
- A twist ``xi (..., 6)`` is ``(omega, v)``: rotation part first, then the translational part;
  ``se3_exp(xi) = expm([[hat(omega), v], [0, 0]])`` is a ``(..., 4, 4)`` rigid transform.
- ``rotvec_translation (..., 6)`` is the OpenCV / BPnPNet ``(rvec, tvec)`` pair: the transform
  is ``[so3_exp(rvec), tvec]`` (the translation is *not* passed through the left Jacobian).

Every coefficient that is 0/0 at theta = 0 (sin t / t, (1 - cos t) / t^2, ...) is evaluated by a
Taylor polynomial in ``theta^2`` on a small-angle branch, and the branch not taken is fed a safe
argument, so first and second derivatives are finite (and exact) at 0. ``so3_log`` uses a
separate branch for angles above pi/2 that recovers the axis from the symmetric part of R, so
its value and derivatives stay accurate up to (not at) pi, where the logarithm itself jumps.
"""

from __future__ import annotations

import torch

# theta^2 below which the Taylor polynomials (terms through theta^8, truncation < 1e-17) are used
_SMALL_THETA2 = 1e-2
# sin^2(theta) below which (and cos(theta) > 0) so3_log uses its series for asin(s)/s
_SMALL_SIN2 = 1e-2


def hat(omega: torch.Tensor) -> torch.Tensor:
    """``omega (..., 3)`` -> skew-symmetric ``(..., 3, 3)`` with ``hat(a) @ b = a x b``."""
    x, y, z = omega.unbind(-1)
    o = torch.zeros_like(x)
    return torch.stack([o, -z, y, z, o, -x, -y, x, o], dim=-1).reshape(*omega.shape[:-1], 3, 3)


def vee(matrix: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`hat` on the antisymmetric part: ``(..., 3, 3)`` -> ``(..., 3)``."""
    return 0.5 * torch.stack(
        [
            matrix[..., 2, 1] - matrix[..., 1, 2],
            matrix[..., 0, 2] - matrix[..., 2, 0],
            matrix[..., 1, 0] - matrix[..., 0, 1],
        ],
        dim=-1,
    )


def _series(x: torch.Tensor, coefficients: tuple[float, ...]) -> torch.Tensor:
    out = torch.full_like(x, coefficients[-1])
    for c in reversed(coefficients[:-1]):
        out = out * x + c
    return out


# Taylor coefficients in x = theta^2
_A = (1.0, -1 / 6, 1 / 120, -1 / 5040, 1 / 362880)  # sin(t) / t
_B = (1 / 2, -1 / 24, 1 / 720, -1 / 40320, 1 / 3628800)  # (1 - cos t) / t^2
_C = (1 / 6, -1 / 120, 1 / 5040, -1 / 362880, 1 / 39916800)  # (t - sin t) / t^3
_D = (
    1 / 12,
    1 / 720,
    1 / 30240,
    1 / 1209600,
    1 / 47900160,
)  # (1 - t sin t / (2 (1 - cos t))) / t^2
# asin(s) / s in y = s^2
_ASIN = (1.0, 1 / 6, 3 / 40, 5 / 112, 35 / 1152, 63 / 2816)


def _coefficients(theta2: torch.Tensor, which: str) -> torch.Tensor:
    """Rodrigues-type coefficient ``which`` in {A, B, C, D} of ``theta^2``, finite derivatives at
    0."""
    small = theta2 < _SMALL_THETA2
    safe2 = torch.where(small, torch.ones_like(theta2), theta2)
    t = safe2.sqrt()
    if which == "A":
        big = torch.sin(t) / t
    elif which == "B":
        big = 2 * torch.sin(0.5 * t) ** 2 / safe2
    elif which == "C":
        big = (t - torch.sin(t)) / (safe2 * t)
    else:
        half = 0.5 * t  # t sin t / (2 (1 - cos t)) = (t/2) cot(t/2)
        big = (1 - half * torch.cos(half) / torch.sin(half)) / safe2
    series = _series(
        torch.where(small, theta2, torch.zeros_like(theta2)),
        {"A": _A, "B": _B, "C": _C, "D": _D}[which],
    )
    return torch.where(small, series, big)


def _coefficients_abc(theta2: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``_coefficients(theta2, w)`` for ``w`` = A, B, C, bit for bit, in one pass: the branch
    test, ``sin t`` and one Horner evaluation (the three polynomials side by side) shared."""
    small = theta2 < _SMALL_THETA2
    safe2 = torch.where(small, torch.ones_like(theta2), theta2)
    t = safe2.sqrt()
    sin = torch.sin(t)
    big = torch.stack(
        [sin / t, 2 * torch.sin(0.5 * t) ** 2 / safe2, (t - sin) / (safe2 * t)], dim=-1
    )
    x = torch.where(small, theta2, torch.zeros_like(theta2))[..., None]
    coefficients = torch.tensor(
        [_A, _B, _C], dtype=theta2.dtype, device=theta2.device
    ).t()  # (5, 3)
    series = coefficients[-1].expand_as(big)
    for c in reversed(coefficients[:-1].unbind(0)):
        series = series * x + c
    return torch.where(small[..., None], series, big).unbind(-1)


def so3_exp(omega: torch.Tensor) -> torch.Tensor:
    """Rotation vector ``omega (..., 3)`` (radians) -> rotation matrix ``(..., 3, 3)``."""
    theta2 = (omega * omega).sum(-1)
    a = _coefficients(theta2, "A")[..., None, None]
    b = _coefficients(theta2, "B")[..., None, None]
    w = hat(omega)
    eye = torch.eye(3, dtype=omega.dtype, device=omega.device)
    return eye + a * w + b * (w @ w)


def so3_log(rotation: torch.Tensor) -> torch.Tensor:
    """Rotation matrix ``(..., 3, 3)`` -> rotation vector ``(..., 3)`` with angle in [0, pi].

    Three branches: series for small angles, ``atan2`` for angles up to pi/2, and the axis from
    the symmetric part ``(R + R^T)/2 - cos(theta) I = (1 - cos theta) n n^T`` beyond pi/2. At
    exactly pi the sign of the axis is arbitrary (the logarithm is discontinuous there).
    """
    v = vee(rotation)  # sin(theta) * axis
    c = 0.5 * (rotation[..., 0, 0] + rotation[..., 1, 1] + rotation[..., 2, 2] - 1)  # cos(theta)
    s2 = (v * v).sum(-1)

    small = (s2 < _SMALL_SIN2) & (c > 0)
    near_pi = c <= 0
    general = ~(small | near_pi)

    # small angles: theta / sin(theta) as a series in sin^2
    small_factor = _series(torch.where(small, s2, torch.zeros_like(s2)), _ASIN)
    out_small = small_factor[..., None] * v

    # up to pi/2: theta = atan2(|v|, c), omega = theta / |v| * v
    s_safe = torch.where(general, s2, torch.ones_like(s2)).sqrt()
    c_general = torch.where(general, c, torch.ones_like(c))
    out_general = (torch.atan2(s_safe, c_general) / s_safe)[..., None] * v

    # beyond pi/2: axis from the column of the symmetric part with the largest diagonal
    eye = torch.eye(3, dtype=rotation.dtype, device=rotation.device)
    c_pi = torch.where(near_pi, c, -torch.ones_like(c))
    sym = 0.5 * (rotation + rotation.transpose(-1, -2)) - c_pi[..., None, None] * eye
    diag = torch.diagonal(sym, dim1=-2, dim2=-1)
    k = diag.argmax(-1)
    col = torch.gather(sym, -1, k[..., None, None].expand(*sym.shape[:-1], 1))[..., 0]
    col_norm2 = (col * col).sum(-1)
    col_norm = torch.where(near_pi & (col_norm2 > 0), col_norm2, torch.ones_like(col_norm2)).sqrt()
    axis = col / col_norm[..., None]
    sign = torch.where((axis * v).sum(-1) < 0, -torch.ones_like(c), torch.ones_like(c))
    axis = axis * sign[..., None]
    theta_pi = torch.atan2((axis * v).sum(-1), c_pi)
    out_pi = theta_pi[..., None] * axis

    out = torch.where(small[..., None], out_small, out_general)
    return torch.where(near_pi[..., None], out_pi, out)


def se3_exp(xi: torch.Tensor) -> torch.Tensor:
    """Twist ``xi (..., 6) = (omega, v)`` -> rigid transform ``(..., 4, 4)``.

    ``R = so3_exp(omega)``, ``t = V(omega) v`` with the left Jacobian
    ``V = I + B hat(omega) + C hat(omega)^2``.
    """
    omega, v = xi[..., :3], xi[..., 3:]
    theta2 = (omega * omega).sum(-1)
    a, b, c = (x[..., None, None] for x in _coefficients_abc(theta2))
    w = hat(omega)
    w2 = w @ w
    eye = torch.eye(3, dtype=xi.dtype, device=xi.device)
    rotation = eye + a * w + b * w2
    translation = ((eye + b * w + c * w2) @ v[..., None])[..., 0]
    return _assemble(rotation, translation)


def se3_log(transform: torch.Tensor) -> torch.Tensor:
    """Rigid transform ``(..., 4, 4)`` -> twist ``(..., 6) = (omega, v)`` (inverse of
    :func:`se3_exp`)."""
    omega = so3_log(transform[..., :3, :3])
    theta2 = (omega * omega).sum(-1)
    d = _coefficients(theta2, "D")[..., None, None]
    w = hat(omega)
    eye = torch.eye(3, dtype=transform.dtype, device=transform.device)
    v_inv = eye - 0.5 * w + d * (w @ w)
    v = (v_inv @ transform[..., :3, 3:4])[..., 0]
    return torch.cat([omega, v], dim=-1)


def rotvec_translation_to_transform(params: torch.Tensor) -> torch.Tensor:
    """``(..., 6) = (rvec, tvec)`` (OpenCV convention: ``x_cam = R(rvec) x + tvec``) ->
    ``(..., 4, 4)``."""
    return _assemble(so3_exp(params[..., :3]), params[..., 3:])


def rotation_angle(rotation: torch.Tensor) -> torch.Tensor:
    """Geodesic angle (radians, in [0, pi]) of ``rotation (..., 3, 3)``; robust near 0 and pi.

    For the error between two rotations pass ``R_a^T @ R_b``. Not differentiable at 0.
    """
    s = vee(rotation).norm(dim=-1)
    c = 0.5 * (rotation[..., 0, 0] + rotation[..., 1, 1] + rotation[..., 2, 2] - 1)
    return torch.atan2(s, c)


def _assemble(rotation: torch.Tensor, translation: torch.Tensor) -> torch.Tensor:
    top = torch.cat([rotation, translation[..., None]], dim=-1)
    bottom = torch.zeros(*rotation.shape[:-2], 1, 4, dtype=rotation.dtype, device=rotation.device)
    bottom[..., 0, 3] = 1
    return torch.cat([top, bottom], dim=-2)
