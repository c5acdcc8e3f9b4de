r"""The firmware's own arithmetic: sin, cos, atan2, exp and log from + - * /, sqrt and bits.

libm's transcendentals are not correctly rounded and differ between glibc and newlib, so the
firmware carries its own, and this module is their Python model. Every function runs
elementwise on numpy arrays of one scalar type (float32 or float64), and every element goes
through exactly the IEEE operations, in exactly the order, that the generated C performs
(``codegen/templates/c/math.c.j2``, whose functions name their twins here). Nothing here is
computed in Python floats; constants are rounded once to the scalar type, and those same
values are emitted into the C as hex literals.

Methods (one per function, both types):

* rounding: :math:`\operatorname{rint}(x) = (x + M) - M` with :math:`M = 1.5 \cdot 2^{p-1}`
  (p the significand bits), exact round-half-even for :math:`|x| < 2^{p-2}`;
  floor from rint with one correction.
* sin, cos: :math:`k = \operatorname{rint}(2x/\pi)`, Cody-Waite reduction
  :math:`r = ((x - k P_1) - k P_2) - k P_3` with :math:`P_1, P_2` short enough that
  :math:`k P_i` is exact for :math:`|k| < 2^{12}`, then Taylor polynomials on
  :math:`|r| \le \pi/4` in Horner form, the quadrant ``k mod 4`` choosing sign and function.
  Domain :math:`|x| \le 6400`; outside it (and for NaN, Inf) both are NaN.
* atan2: octant reduction to :math:`t = \min/\max \in [0, 1]`, then
  :math:`\operatorname{atan} t = \pi/4 + \operatorname{atan}\frac{t-1}{t+1}` above
  :math:`\tan(\pi/8)`, a Taylor polynomial on :math:`|u| \le \tan(\pi/8)`, and the quadrant.
  :math:`\operatorname{atan2}(\pm 0, \pm 0) = 0`.
* exp (for the logistic): argument clamped to :math:`\pm 80` (float) or :math:`\pm 700`
  (double), :math:`k = \operatorname{rint}(x/\ln 2)`, two-part :math:`\ln 2`, Taylor on
  :math:`|r| \le \ln 2 / 2`, and :math:`2^k` built from its exponent bits.
* log (for the entropy feature): exponent and significand from the bits, the significand
  moved to :math:`[\sqrt{1/2}, \sqrt 2)`, :math:`\ln m = 2\,\operatorname{artanh}\frac{m-1}{m+1}`
  by its series. Defined for positive normal finite x, NaN elsewhere.

The number of Taylor terms is chosen per type so that the truncation error is below a quarter
ulp at the end of the reduced interval; tests/test_numerics.py states the measured errors in
ulps against numpy.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

# pi to 50 digits: the reduction constants are split from this, not from a rounded double.
PI = Fraction("3.14159265358979323846264338327950288419716939937510")
LN2 = Fraction("0.69314718055994530941723212145817656807550013436026")
SQRT_HALF = Fraction("0.70710678118654752440084436210484903928483593768847")
TAN_PI_8 = Fraction("0.41421356237309504880168872420969807856967187537695")
REDUCTION_BITS = 12  # |k| < 2^12 keeps k * P1 and k * P2 exact
SINCOS_LIMIT = 6400.0


def _round_to(value: Fraction, dtype) -> np.generic:
    """The nearest value of the scalar type (ties to even), via an exact decimal string."""
    # float() of a Fraction is correctly rounded to double; for float32, round the exact
    # value directly rather than double-rounding through float64.
    if np.dtype(dtype) == np.float64:
        return np.float64(float(value))
    candidate = np.float32(float(value))
    below = np.nextafter(candidate, np.float32(-np.inf))
    above = np.nextafter(candidate, np.float32(np.inf))
    best = min(
        (below, candidate, above),
        key=lambda c: (abs(Fraction(float(c)) - value), int(np.array(c).view(np.uint32)) & 1),
    )
    return np.float32(best)


def _truncate_bits(value: Fraction, significant: int) -> Fraction:
    """value truncated to ``significant`` significant bits (exactly representable)."""
    exponent = math.floor(math.log2(value))
    scale = Fraction(2) ** (significant - 1 - exponent)
    return Fraction(math.floor(value * scale)) / scale


def _factorial(n: int) -> int:
    return math.factorial(n)


class Numerics:
    """The firmware's scalar arithmetic for one type; all methods are elementwise."""

    def __init__(self, dtype):
        self.dtype = np.dtype(dtype)
        if self.dtype not in (np.float32, np.float64):
            raise ValueError(f"scalar type must be float32 or float64, got {self.dtype}")
        self.T = self.dtype.type
        single = self.dtype == np.float32
        self.precision = 24 if single else 53
        self.int_type = np.int32 if single else np.int64
        self.uint_type = np.uint32 if single else np.uint64
        self.exponent_shift = 23 if single else 52
        self.exponent_bias = 127 if single else 1023
        self.exponent_mask = 0xFF if single else 0x7FF
        self.exp_limit = 80.0 if single else 700.0
        r = self.round
        p = self.precision
        self.zero, self.one, self.half, self.two = r(0), r(1), r(Fraction(1, 2)), r(2)
        self.magic = r(Fraction(3, 2) * 2 ** (p - 1))
        self.pi = r(PI)
        self.two_pi = r(2 * PI)
        self.half_pi = r(PI / 2)
        self.quarter_pi = r(PI / 4)
        self.inv_two_pi = r(1 / (2 * PI))
        self.two_over_pi = r(2 / PI)
        p1 = _truncate_bits(PI / 2, p - REDUCTION_BITS)
        p2 = _truncate_bits(PI / 2 - p1, p - REDUCTION_BITS)
        self.pio2 = (r(p1), r(p2), r(PI / 2 - p1 - p2))
        self.sincos_limit = r(SINCOS_LIMIT)
        quarter = PI / 4
        self.sin_coeffs = self._series(
            lambda n: Fraction((-1) ** n, _factorial(2 * n + 1)), lambda n: quarter ** (2 * n)
        )
        self.cos_coeffs = self._series(
            lambda n: Fraction((-1) ** n, _factorial(2 * n)), lambda n: quarter ** (2 * n)
        )
        self.tan_pi_8 = r(TAN_PI_8)
        self.atan_coeffs = self._series(
            lambda n: Fraction((-1) ** n, 2 * n + 1), lambda n: TAN_PI_8 ** (2 * n)
        )
        self.ln2 = r(LN2)
        ln2_hi = _truncate_bits(LN2, p - REDUCTION_BITS)
        self.ln2_hi, self.ln2_lo = r(ln2_hi), r(LN2 - ln2_hi)
        self.inv_ln2 = r(1 / LN2)
        half_ln2 = LN2 / 2
        self.exp_coeffs = self._series(lambda n: Fraction(1, _factorial(n)), lambda n: half_ln2**n)
        self.sqrt2 = r(1 / SQRT_HALF)
        s_max = (1 / SQRT_HALF - 1) / (1 / SQRT_HALF + 1)
        self.log_coeffs = self._series(lambda n: Fraction(1, 2 * n + 1), lambda n: s_max ** (2 * n))

    def round(self, value) -> np.generic:
        return _round_to(Fraction(value), self.dtype)

    def _series(self, coefficient, magnitude) -> tuple[np.generic, ...]:
        """Coefficients c_0, c_1, ... of a series, up to the first term whose size at the end
        of the reduced interval is below 2^-(p+2) (a quarter ulp of 1)."""
        limit = Fraction(1, 2 ** (self.precision + 2))
        terms = []
        n = 0
        while True:
            terms.append(self.round(coefficient(n)))
            n += 1
            if abs(coefficient(n)) * magnitude(n) < limit:
                return tuple(terms)

    # -- helpers ---------------------------------------------------------------------------

    def array(self, x) -> np.ndarray:
        return np.asarray(x, dtype=self.dtype)

    def horner(self, coeffs, z):
        """c_0 + z (c_1 + z (c_2 + ...)), innermost first, as the C loop does."""
        acc = np.full(np.shape(z), coeffs[-1], dtype=self.dtype)
        for c in coeffs[-2::-1]:
            acc = c + z * acc
        return acc

    def select(self, condition, a, b):
        return np.where(condition, a, b).astype(self.dtype, copy=False)

    def bits_to_real(self, bits):
        """The values whose bit patterns are ``bits`` (the C's memcpy from the integer)."""
        bits = np.asarray(bits, dtype=self.uint_type)
        return np.atleast_1d(bits).view(self.dtype).reshape(bits.shape)

    def real_to_bits(self, x):
        """The bit patterns of ``x`` as unsigned integers of its width (the C's memcpy)."""
        x = self.array(x)
        return np.atleast_1d(x).view(self.uint_type).reshape(x.shape)

    def rint(self, x):
        return (x + self.magic) - self.magic

    def floor(self, x):
        k = self.rint(x)
        return k - self.select(k > x, self.one, self.zero)

    def abs(self, x):
        return self.select(x < self.zero, -x, x)

    # -- angles ----------------------------------------------------------------------------

    def wrap(self, a):
        """a - 2 pi floor((a + pi) / 2 pi): [-pi, pi), inputs inside returned unchanged."""
        return a - self.two_pi * self.floor((a + self.pi) / self.two_pi)

    def wrap_near(self, a):
        """a - 2 pi rint(a / 2 pi), for a within (-3 pi, 3 pi)."""
        return a - self.two_pi * self.rint(a * self.inv_two_pi)

    # -- transcendentals -------------------------------------------------------------------

    def sincos(self, x):
        x = self.array(x)
        valid = self.abs(x) <= self.sincos_limit  # False for NaN too
        x = self.select(valid, x, self.zero)
        k = self.rint(x * self.two_over_pi)
        p1, p2, p3 = self.pio2
        r = ((x - k * p1) - k * p2) - k * p3
        z = r * r
        s = r + (r * z) * self.horner(self.sin_coeffs[1:], z)
        c = self.one + z * self.horner(self.cos_coeffs[1:], z)
        quadrant = k.astype(self.int_type) & 3
        sin = self.select(
            quadrant == 0, s, self.select(quadrant == 1, c, self.select(quadrant == 2, -s, -c))
        )
        cos = self.select(
            quadrant == 0, c, self.select(quadrant == 1, -s, self.select(quadrant == 2, -c, s))
        )
        nan = self.T(np.nan)
        return self.select(valid, sin, nan), self.select(valid, cos, nan)

    def sin(self, x):
        return self.sincos(x)[0]

    def cos(self, x):
        return self.sincos(x)[1]

    def atan2(self, y, x):
        y, x = np.broadcast_arrays(self.array(y), self.array(x))
        ax, ay = self.abs(x), self.abs(y)
        big = self.select(ay > ax, ay, ax)
        small = self.select(ay > ax, ax, ay)
        both_zero = big == self.zero
        t = small / self.select(both_zero, self.one, big)
        reduce = t > self.tan_pi_8
        u = self.select(reduce, (t - self.one) / (t + self.one), t)
        base = self.select(reduce, self.quarter_pi, self.zero)
        z = u * u
        a = base + (u + (u * z) * self.horner(self.atan_coeffs[1:], z))
        a = self.select(ay > ax, self.half_pi - a, a)
        a = self.select(x < self.zero, self.pi - a, a)
        a = self.select(y < self.zero, -a, a)
        a = self.select(both_zero, self.zero, a)
        nan_in = (x != x) | (y != y)
        return self.select(nan_in, x + y, a)

    def _power_of_two(self, k):
        """2^k from its exponent bits, for integer-valued k in the normal range."""
        bits = (k.astype(self.int_type) + self.exponent_bias).astype(self.uint_type)
        return self.bits_to_real(bits << self.uint_type(self.exponent_shift))

    def exp(self, x):
        x = self.array(x)
        nan_in = x != x
        limit = self.T(self.exp_limit)
        x = self.select(x > limit, limit, x)
        x = self.select(x < -limit, -limit, x)
        x = self.select(nan_in, self.zero, x)
        k = self.rint(x * self.inv_ln2)
        r = (x - k * self.ln2_hi) - k * self.ln2_lo
        e = self.horner(self.exp_coeffs, r)
        return self.select(nan_in, self.T(np.nan), e * self._power_of_two(k))

    def sigmoid(self, z):
        return self.one / (self.one + self.exp(-self.array(z)))

    def log(self, x):
        x = self.array(x)
        bits = self.real_to_bits(x)
        biased = (bits >> self.uint_type(self.exponent_shift)) & self.uint_type(self.exponent_mask)
        valid = (x > self.zero) & (biased != 0) & (biased != self.exponent_mask)
        mantissa_bits = (bits & self.uint_type((1 << self.exponent_shift) - 1)) | (
            self.uint_type(self.exponent_bias) << self.uint_type(self.exponent_shift)
        )
        m = self.bits_to_real(mantissa_bits)  # [1, 2)
        e = biased.astype(self.int_type) - self.exponent_bias
        high = m > self.sqrt2
        m = self.select(high, m * self.half, m)
        e = e + high.astype(self.int_type)
        s = (m - self.one) / (m + self.one)
        z = s * s
        log_m = self.two * (s + (s * z) * self.horner(self.log_coeffs[1:], z))
        ef = e.astype(self.dtype)
        result = ef * self.ln2_hi + (log_m + ef * self.ln2_lo)
        return self.select(valid, result, self.T(np.nan))


_CACHE: dict[str, Numerics] = {}


def numerics(scalar: str) -> Numerics:
    """The shared Numerics for 'float' or 'double'."""
    if scalar not in ("float", "double"):
        raise ValueError(f"scalar must be 'float' or 'double', got {scalar!r}")
    if scalar not in _CACHE:
        _CACHE[scalar] = Numerics(np.float32 if scalar == "float" else np.float64)
    return _CACHE[scalar]
