"""2×2 and 3×3 linear solves on plain floats (Cramer's rule), for the tick and plant paths.

At this size numpy's per-call overhead is many times the arithmetic (docs/architecture.md, the layers), so the
small systems of the statics, the trajectory and the plant's end stops are solved here, entry by
entry. The matrix is passed row by row. An exactly singular (or NaN) determinant gives NaN
solutions rather than an exception, so a caller in the tick degrades instead of raising.
"""

from __future__ import annotations

_NAN = float("nan")


def solve2(a11: float, a12: float, a21: float, a22: float, b1: float, b2: float) -> tuple[float, float]:
    """Solve [[a11, a12], [a21, a22]] x = (b1, b2) by Cramer's rule.

    Parameters
    ----------
    a11, a12, a21, a22 : float
        The matrix, row by row.
    b1, b2 : float
        The right-hand side.

    Returns
    -------
    tuple of 2 float
        x; NaN when the determinant is 0 or NaN.
    """
    det = a11 * a22 - a12 * a21
    if det == 0.0 or det != det:
        return (_NAN, _NAN)
    return ((b1 * a22 - a12 * b2) / det, (a11 * b2 - a21 * b1) / det)


def solve3(
    a11: float, a12: float, a13: float,
    a21: float, a22: float, a23: float,
    a31: float, a32: float, a33: float,
    b1: float, b2: float, b3: float,
) -> tuple[float, float, float]:
    """Solve the 3×3 system A x = b by Cramer's rule (cofactor expansion along the first row).

    Parameters
    ----------
    a11, a12, a13, a21, a22, a23, a31, a32, a33 : float
        The matrix A, row by row.
    b1, b2, b3 : float
        The right-hand side b.

    Returns
    -------
    tuple of 3 float
        x; NaN when det A is 0 or NaN.
    """
    k11 = a22 * a33 - a23 * a32
    k12 = a23 * a31 - a21 * a33
    k13 = a21 * a32 - a22 * a31
    det = a11 * k11 + a12 * k12 + a13 * k13
    if det == 0.0 or det != det:
        return (_NAN, _NAN, _NAN)
    inv = 1.0 / det
    return (
        (b1 * k11 + a12 * (b3 * a23 - b2 * a33) + a13 * (b2 * a32 - b3 * a22)) * inv,
        (a11 * (b2 * a33 - b3 * a23) + b1 * k12 + a13 * (b3 * a21 - b2 * a31)) * inv,
        (a11 * (b3 * a22 - b2 * a32) + a12 * (b2 * a31 - b3 * a21) + b1 * k13) * inv,
    )


__all__ = ["solve2", "solve3"]
