"""Exponential Rosenbrock-Euler increments for small stiff systems.

For ``x' = f(x)`` with Jacobian ``A`` at the start of a step, the increment over ``h`` is
``h phi1(h A) f(x)`` and its time integral ``h^2 phi2(h A) f(x)``, with
``phi1(z) = (e^z - 1) / z`` and ``phi2(z) = (e^z - 1 - z) / z^2``.  The step is exact for
linear systems with constant input, second order otherwise, and stable at any stiffness,
which is what the LuGre bristle (poles near -1e5) needs at a 1 ms step.  The 2x2 matrix
functions are evaluated in closed form from the eigenvalues.
"""

from __future__ import annotations

import cmath
import math

_SMALL = 1e-3  # below this |z|, the series are exact to double precision


def phi1(z: float) -> float:
    if abs(z) < _SMALL:
        return 1.0 + z * (0.5 + z * (1.0 / 6.0 + z / 24.0))
    return math.expm1(z) / z


def phi2(z: float) -> float:
    if abs(z) < _SMALL:
        return 0.5 + z * (1.0 / 6.0 + z * (1.0 / 24.0 + z / 120.0))
    return (math.expm1(z) - z) / (z * z)


def phi12(z: float) -> tuple[float, float]:
    """``(phi1(z), phi2(z))`` from one ``expm1``."""
    if abs(z) < _SMALL:
        return (
            1.0 + z * (0.5 + z * (1.0 / 6.0 + z / 24.0)),
            0.5 + z * (1.0 / 6.0 + z * (1.0 / 24.0 + z / 120.0)),
        )
    em1 = math.expm1(z)
    return em1 / z, (em1 - z) / (z * z)


def _phi12c(z: complex) -> tuple[complex, complex]:
    """``(phi1(z), phi2(z))`` of a complex ``z`` from one ``exp``."""
    if abs(z) < _SMALL:
        return (
            1.0 + z * (0.5 + z * (1.0 / 6.0 + z / 24.0)),
            0.5 + z * (1.0 / 6.0 + z * (1.0 / 24.0 + z / 120.0)),
        )
    e = cmath.exp(z)
    return (e - 1.0) / z, (e - 1.0 - z) / (z * z)


def _dphi1(z: float) -> float:
    # phi1' = phi1 - phi2
    return phi1(z) - phi2(z)


def _dphi2(z: float) -> float:
    # phi2' = (phi1 - 2 phi2) / z, with the series near zero
    if abs(z) < 1e-2:
        return 1.0 / 6.0 + z * (1.0 / 12.0 + z * (1.0 / 40.0 + z / 180.0))
    return (phi1(z) - 2.0 * phi2(z)) / z


def scalar_step(jac: float, f: float, h: float) -> tuple[float, float]:
    """Increment and its integral for a scalar state: ``(h phi1(h a) f, h^2 phi2(h a) f)``."""
    p1, p2 = phi12(h * jac)
    return h * p1 * f, h * h * p2 * f


def pair_step(
    a11: float, a12: float, a21: float, a22: float, f1: float, f2: float, h: float
) -> tuple[float, float, float]:
    """Increment of a 2-state system and the integral of its first component.

    Returns ``(d1, d2, i1)`` with ``(d1, d2) = h phi1(h A) f`` and ``i1`` the first
    component of ``h^2 phi2(h A) f``, for ``A = [[a11, a12], [a21, a22]]``.
    """
    m = 0.5 * (a11 + a22)
    p = 0.5 * (a11 - a22)
    # A - m I = [[p, a12], [a21, -p]], whose square is disc * I
    b1 = p * f1 + a12 * f2
    b2 = a21 * f1 - p * f2
    z = h * m
    dz2 = (p * p + a12 * a21) * h * h
    if dz2 > 1e-12:  # real eigenvalues (LuGre's stiff bristle, most samples): phi12 inlined
        dh = math.sqrt(dz2)
        za, zb = z + dh, z - dh
        if -_SMALL < za < _SMALL:
            p1a, p2a = phi12(za)
        else:
            em1 = math.expm1(za)
            p1a, p2a = em1 / za, (em1 - za) / (za * za)
        if -_SMALL < zb < _SMALL:
            p1b, p2b = phi12(zb)
        else:
            em1 = math.expm1(zb)
            p1b, p2b = em1 / zb, (em1 - zb) / (zb * zb)
        al1, be1 = 0.5 * (p1a + p1b), (p1a - p1b) / (2.0 * dh)
        al2, be2 = 0.5 * (p2a + p2b), (p2a - p2b) / (2.0 * dh)
    elif dz2 < -1e-12:
        w = math.sqrt(-dz2)
        zc = complex(z, w)
        c1, c2 = _phi12c(zc)  # complex eigenvalues (the hydraulic plant's, most samples)
        al1, be1 = c1.real, c1.imag / w
        al2, be2 = c2.real, c2.imag / w
    else:  # double eigenvalue: the divided differences become derivatives
        al1, be1 = phi1(z), _dphi1(z)
        al2, be2 = phi2(z), _dphi2(z)
    hb1, hb2 = h * b1, h * b2
    return (
        h * (al1 * f1 + be1 * hb1),
        h * (al1 * f2 + be1 * hb2),
        h * h * (al2 * f1 + be2 * hb1),
    )
