"""Lighthill's travelling wave (Eq 3.5 / 4.1) and the swim-wave path (Eq 4.2).

Eq 4.1, the body wave of a swimming fish:

    y(x, t) = (c1 x + c2 x^2) sin(k x + w t),   k = 2 pi / lambda,  w = 2 pi / M,

with lambda = 0.15 m and M = 32 (Ch 3.2.1.3; Appendix A takes c1 = c2 = 1). x is
in metres along the insertion axis, t in seconds (w is in rad/s with M read as
32 s per wave period), y in metres.

Eq 4.2 freezes the wave at t = 0 as the path of the tip, y(x) = A(x) sin(k x)
with A = c1 x + c2 x^2; its derivatives are exact:

    y'   = A' s + k A c
    y''  = (2 c2 - k^2 A) s + 2 k A' c                     (Eq 4.6's integrand)
    y''' = 6 c2 k c - 3 k^2 A' s - k^3 A c

where s = sin(kx), c = cos(kx), A' = c1 + 2 c2 x.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import InputError

__all__ = [
    "TravellingWave",
    "SwimPath",
    "AppendixAValues",
    "APPENDIX_A_PRINTED",
    "APPENDIX_A_WAVELENGTH_M",
    "APPENDIX_A_RESOLUTION",
    "appendix_a_joint_values",
]

F64 = NDArray[np.float64]

APPENDIX_A_WAVELENGTH_M = 0.15
APPENDIX_A_RESOLUTION = 32.0
APPENDIX_A_PRINTED = (0.01, 0.02, 0.03)
"""Appendix A's printed q2, q3, q4 (t_f = 5 s at x = 5, 10, 15 cm)."""


def _arr(v: ArrayLike, field: str) -> F64:
    a = np.asarray(v, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise InputError(field, a.tolist(), "every value must be finite")
    return a


@dataclass(frozen=True)
class TravellingWave:
    """Eq 4.1: y = (c1 x + c2 x^2) sin(k x + w t).

    Attributes
    ----------
    c1 : float
        Linear amplitude coefficient (dimensionless: y/x).
    c2 : float
        Quadratic amplitude coefficient (1/m).
    wavelength_m : float
        lambda (m); k = 2 pi / lambda.
    resolution : float
        M; w = 2 pi / M (rad/s).
    """

    c1: float = 1.0
    c2: float = 1.0
    wavelength_m: float = APPENDIX_A_WAVELENGTH_M
    resolution: float = APPENDIX_A_RESOLUTION

    def __post_init__(self) -> None:
        for name in ("c1", "c2", "wavelength_m", "resolution"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise InputError(name, v, "must be finite")
        if self.wavelength_m <= 0.0:
            raise InputError("wavelength_m", self.wavelength_m, "must be > 0 m")
        if self.resolution <= 0.0:
            raise InputError("resolution", self.resolution, "M must be > 0")

    @property
    def k_per_m(self) -> float:
        return 2.0 * math.pi / self.wavelength_m

    @property
    def w_rad_per_s(self) -> float:
        return 2.0 * math.pi / self.resolution

    def _parts(self, x_m: ArrayLike, t_s: ArrayLike) -> tuple[F64, F64, F64]:
        x = _arr(x_m, "x_m")
        t = _arr(t_s, "t_s")
        amp = self.c1 * x + self.c2 * x * x
        phase = self.k_per_m * x + self.w_rad_per_s * t
        return x, amp, phase

    def y(self, x_m: ArrayLike, t_s: ArrayLike) -> F64:
        """Lateral displacement (m), broadcast over x and t."""
        _, amp, phase = self._parts(x_m, t_s)
        return amp * np.sin(phase)

    def dydt(self, x_m: ArrayLike, t_s: ArrayLike) -> F64:
        """dy/dt = w (c1 x + c2 x^2) cos(k x + w t) (m/s), Eq 7.3."""
        _, amp, phase = self._parts(x_m, t_s)
        return self.w_rad_per_s * amp * np.cos(phase)

    def dydx(self, x_m: ArrayLike, t_s: ArrayLike) -> F64:
        """dy/dx = (c1 + 2 c2 x) sin(kx + wt) + k (c1 x + c2 x^2) cos(kx + wt)."""
        x, amp, phase = self._parts(x_m, t_s)
        return (self.c1 + 2.0 * self.c2 * x) * np.sin(phase) + self.k_per_m * amp * np.cos(phase)


class AppendixAValues(NamedTuple):
    """Appendix A's joint values: computed from Eq 7.3 and as printed."""

    x_m: tuple[float, ...]
    t_s: float
    computed: tuple[float, ...]
    printed: tuple[float, ...]


def appendix_a_joint_values(
    *, t_s: float = 5.0, x_m: tuple[float, ...] = (0.05, 0.10, 0.15), wave: TravellingWave | None = None
) -> AppendixAValues:
    """dy/dt of Appendix A's wave at the joints (Eq 7.3) next to the printed 0.01, 0.02, 0.03.

    The printed values do not follow from Eq 7.3: with k = 2 pi / 0.15 m and
    w = 2 pi / 32 the formula gives about -0.0103, 0.0096, 0.0188 (see
    docs/errata/trajectory-wave-energy.md).
    """
    wv = wave if wave is not None else TravellingWave()
    vals = wv.dydt(np.asarray(x_m, dtype=np.float64), t_s)
    return AppendixAValues(tuple(float(v) for v in x_m), float(t_s), tuple(float(v) for v in vals), APPENDIX_A_PRINTED)


@dataclass(frozen=True)
class SwimPath:
    """Eq 4.2: the path y(x) = (c1 x + c2 x^2) sin(k x) (m) with exact derivatives.

    Attributes
    ----------
    c1 : float
        Dimensionless.
    c2 : float
        1/m.
    k : float
        Wave number (rad/m).
    """

    c1: float
    c2: float
    k: float

    def _base(self, x_m: ArrayLike) -> tuple[F64, F64, F64, F64]:
        x = _arr(x_m, "x_m")
        amp = self.c1 * x + self.c2 * x * x
        damp = self.c1 + 2.0 * self.c2 * x
        return amp, damp, np.sin(self.k * x), np.cos(self.k * x)

    def y(self, x_m: ArrayLike) -> F64:
        amp, _, s, _ = self._base(x_m)
        return amp * s

    def dy(self, x_m: ArrayLike) -> F64:
        amp, damp, s, c = self._base(x_m)
        return damp * s + self.k * amp * c

    def d2y(self, x_m: ArrayLike) -> F64:
        amp, damp, s, c = self._base(x_m)
        k = self.k
        return (2.0 * self.c2 - k * k * amp) * s + 2.0 * k * damp * c

    def d3y(self, x_m: ArrayLike) -> F64:
        amp, damp, s, c = self._base(x_m)
        k = self.k
        return 6.0 * self.c2 * k * c - 3.0 * k * k * damp * s - k**3 * amp * c

    def curvature(self, x_m: ArrayLike) -> F64:
        """Signed curvature y'' / (1 + y'^2)^(3/2) (1/m)."""
        yp = self.dy(x_m)
        return self.d2y(x_m) / (1.0 + yp * yp) ** 1.5

    def heading_rad(self, x_m: ArrayLike) -> F64:
        """Tangent angle atan(y') (rad)."""
        return np.arctan(self.dy(x_m))
