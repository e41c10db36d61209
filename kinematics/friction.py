"""Seal friction of a hydraulic cylinder: the force law shared by the plant and the estimator.

A ram's piston and rod seals resist its motion. The force the chambers' pressures make,
f = p_cap A_cap − p_rod A_rod, reaches the linkage less the friction F(L̇) (L̇ the ram's
extension rate, m/s)::

    F(v) = (F_c + (F_s − F_c) e^{−(v/v_s)²}) tanh(v / v_ε) + b v

Coulomb level F_c, breakaway (stiction) level F_s ≥ F_c with the Stribeck velocity v_s, viscous
coefficient b, and the tanh regularisation of the sign at v_ε (the "stiction band": within
±v_ε the friction is not a function of the velocity on a real seal, anywhere in ±F_s). This is
the static Stribeck curve of Armstrong-Hélouvry, Dupont and Canudas de Wit (1994, "A survey of
models, analysis tools and compensation methods for the control of machines with friction",
Automatica 30(7), their eq. for the Stribeck friction). F is odd in v.

The simulator applies the full law (`sim.plant`, in each ram's force law); a controller that has identified its
machine (`kinematics.identify`) compensates with the Coulomb + viscous part it can identify
(stiction is not identifiable from motion, and at rest any force within ±F_s is possible).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class CylinderFriction:
    """One cylinder's seal friction (see the module docstring).

    Attributes
    ----------
    coulomb_n : float
        F_c, N (≥ 0).
    viscous_n_s_per_m : float
        b, N·s/m (≥ 0).
    stiction_n : float
        F_s, N; NaN (the default) means F_c (no Stribeck peak).
    stribeck_m_s : float
        v_s, m/s (> 0).
    smooth_m_s : float
        v_ε, m/s (> 0).
    """

    coulomb_n: float = 0.0
    viscous_n_s_per_m: float = 0.0
    stiction_n: float = math.nan
    stribeck_m_s: float = 0.01
    smooth_m_s: float = 0.001

    def __post_init__(self) -> None:
        for name in ("coulomb_n", "viscous_n_s_per_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"{name}: must be a finite number ≥ 0, got {v!r}")
        for name in ("stribeck_m_s", "smooth_m_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name}: must be a finite number > 0, got {v!r}")
        s = self.stiction_n
        if isinstance(s, bool) or not isinstance(s, (int, float)):
            raise ValueError(f"stiction_n: must be a number, got {s!r}")
        if s != s:
            object.__setattr__(self, "stiction_n", float(self.coulomb_n))
        elif not math.isfinite(s) or s < self.coulomb_n:
            raise ValueError(f"stiction_n: must be finite and ≥ coulomb_n ({self.coulomb_n!r}), got {s!r}")

    @property
    def is_zero(self) -> bool:
        """No friction at all (the plant's default)."""
        return self.coulomb_n == 0.0 and self.viscous_n_s_per_m == 0.0 and self.stiction_n == 0.0

    def force_n(self, v: float) -> float:
        """F(v), N, for the ram extension rate ``v``, m/s (odd in v; NaN gives NaN)."""
        peak = self.stiction_n - self.coulomb_n
        level = self.coulomb_n + (peak * math.exp(-(v / self.stribeck_m_s) ** 2) if peak else 0.0)
        return level * math.tanh(v / self.smooth_m_s) + self.viscous_n_s_per_m * v

    def slope_n_s_per_m(self, v: float) -> float:
        """dF/dv at ``v``, N·s/m (for an implicit step's linearisation)."""
        vs, ve = self.stribeck_m_s, self.smooth_m_s
        peak = self.stiction_n - self.coulomb_n
        e = math.exp(-(v / vs) ** 2) if peak else 0.0
        level = self.coulomb_n + peak * e
        th = math.tanh(v / ve)
        dlevel = peak * e * (-2.0 * v / (vs * vs)) if peak else 0.0
        return dlevel * th + level * (1.0 - th * th) / ve + self.viscous_n_s_per_m

    def linearised(self, v: float) -> tuple[float, float]:
        """``(a, k)`` with F(u) ≈ a + k u about ``v`` (k = F'(v), a = F(v) − k v; N, N·s/m):
        `force_n` and `slope_n_s_per_m` in one evaluation of the exponential and the tanh, the
        same floating-point operations (the plant's implicit step calls it every step)."""
        vs, ve, b = self.stribeck_m_s, self.smooth_m_s, self.viscous_n_s_per_m
        peak = self.stiction_n - self.coulomb_n
        if peak:
            e = math.exp(-(v / vs) ** 2)
            level = self.coulomb_n + peak * e
            dlevel = peak * e * (-2.0 * v / (vs * vs))
        else:
            level = self.coulomb_n + 0.0
            dlevel = 0.0
        th = math.tanh(v / ve)
        k = dlevel * th + level * (1.0 - th * th) / ve + b
        return level * th + b * v - k * v, k

    def linearisation(self) -> Callable[[float], tuple[float, float]]:
        """``lin(v) -> (a, k)``: `linearised` as a closure over this law's constants, the same
        floating-point operations (the plant's step calls it for every ram every step, where
        re-reading the fields and re-forming F_s − F_c and v_s² each call is a measurable part)."""
        vs, ve, b, coulomb = self.stribeck_m_s, self.smooth_m_s, self.viscous_n_s_per_m, self.coulomb_n
        peak = self.stiction_n - self.coulomb_n
        vs2 = vs * vs
        exp, tanh = math.exp, math.tanh
        if peak:
            def lin(v: float) -> tuple[float, float]:
                e = exp(-(v / vs) ** 2)
                level = coulomb + peak * e
                dlevel = peak * e * (-2.0 * v / vs2)
                th = tanh(v / ve)
                k = dlevel * th + level * (1.0 - th * th) / ve + b
                return level * th + b * v - k * v, k
        else:
            level0 = coulomb + 0.0

            def lin(v: float) -> tuple[float, float]:
                th = tanh(v / ve)
                k = 0.0 * th + level0 * (1.0 - th * th) / ve + b
                return level0 * th + b * v - k * v, k
        return lin


NO_FRICTION = CylinderFriction()

__all__ = ["NO_FRICTION", "CylinderFriction"]
