"""Lower bounds on the formation bias: Theorem 1 as published, and corrected.

The paper is "Semi-centralized control for multi-robot formation and theoretical lower bound";
equation numbers (eq N) are its own, and docs/bounds.md derives the corrected bound. W is the
robot's distance to its goal, with density 2w/l0^2 on [0, l0] (eq 19); each of the n distance
samples is W plus Gaussian noise of standard deviation sigma (eq 20, eq 21); the estimate uses
a b-bit quantisation V (eq 22). Information and entropies are in bits.

Every function broadcasts its arguments (numpy arrays welcome) and returns a float when all of
them are scalars. sigma = 0 is accepted: the samples are exact, I(W;X^n) is infinite, and only
the quantisation term of a bound remains.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.special import ndtr

from protocol.errors import InputError

FloatOrArray = float | NDArray[np.float64]

_LN2 = math.log(2.0)
_TWO_PI_E = 2.0 * math.pi * math.e
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)
# h(W / l0) in bits: eq 39 with l0 = 1, converted from nats.
_UNIT_PRIOR_ENTROPY = (0.5 - _LN2) / _LN2
# h(Xbar) by composite Gauss-Legendre, 16 nodes per panel; panels stop _TAIL noise widths
# outside the prior (the mass beyond is below 1e-22); below _TAU_EXACT the limit h(Xbar) = h(W)
# is used, whose error is about 2.6 * tau bits (docs/bounds.md).
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(16)
_TAIL = 10.0
_TAU_EXACT = 1e-12
# For wide noise (tau > 1): 32 Gauss-Legendre nodes on the unit prior's support [0, 1], and the
# prior mass 2w dw that each carries.
_W_NODES, _W_WEIGHTS = np.polynomial.legendre.leggauss(32)
_W_POINTS = 0.5 * (_W_NODES + 1.0)
_W_MASS = _W_WEIGHTS * _W_POINTS

_RULES: dict[str, tuple[Callable[[NDArray[np.float64]], NDArray[np.bool_]], str]] = {
    "n": (lambda v: v >= 1.0, "n (number of measurements) must be >= 1"),
    "sigma": (lambda v: v >= 0.0, "sigma (measurement standard deviation) must be >= 0"),
    "b": (lambda v: v > 0.0, "b (quantisation bits) must be > 0"),
    "l0": (lambda v: v > 0.0, "l0 (prior radius) must be > 0"),
}


def _checked(**params: ArrayLike) -> list[NDArray[np.float64]]:
    """The parameters as broadcast float arrays, or an InputError naming the bad one."""
    arrays = []
    for name, value in params.items():
        rule, message = _RULES[name]
        try:
            array = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"{message}, got {value!r}") from None
        if not np.all(np.isfinite(array) & rule(array)):
            raise InputError(f"{message} and finite, got {value!r}")
        arrays.append(array)
    try:
        return list(np.broadcast_arrays(*arrays))
    except ValueError:
        shapes = ", ".join(f"{k}{np.shape(v)}" for k, v in params.items())
        raise InputError(f"parameter shapes do not broadcast: {shapes}") from None


def _out(x: NDArray[np.float64]) -> FloatOrArray:
    return float(x) if np.ndim(x) == 0 else x


def _unit_mixture_density(y: NDArray[np.float64], tau: float) -> NDArray[np.float64]:
    """Density of W/l0 + tau*Z, Z standard normal: the prior 2w on [0, 1] smoothed (eq 19, 21)."""
    # Far in the Gaussian tails the terms underflow to 0, which is their value to double precision.
    with np.errstate(under="ignore"):
        if tau > 1.0:
            # The closed form below loses about log10(tau) digits; for a wide Gaussian the
            # integral over w of 2w N(y; w, tau^2) is smooth and Gauss-Legendre in w is exact.
            kernel = np.exp(-0.5 * ((y[:, None] - _W_POINTS) / tau) ** 2) * (_INV_SQRT_2PI / tau)
            return kernel @ _W_MASS
        upper = y / tau
        lower = (y - 1.0) / tau
        # 2y P(lower < Z < upper) + 2 tau (phi(upper) - phi(lower)); P from the tail that keeps
        # its relative accuracy.
        mass = np.where(lower > 0.0, ndtr(-lower) - ndtr(-upper), ndtr(upper) - ndtr(lower))
        pdf_gap = np.exp(-0.5 * upper**2) - np.exp(-0.5 * lower**2)
        return 2.0 * y * mass + 2.0 * tau * _INV_SQRT_2PI * pdf_gap


def _unit_entropy_gap(tau: float) -> float:
    """h(W/l0 + tau*Z) - h(W/l0) in bits (>= 0), by composite Gauss-Legendre quadrature."""
    if tau < _TAU_EXACT:
        return 0.0
    # Panels double in width away from the prior's edges 0 and 1, from tau/8 up to the whole
    # support: they resolve the Gaussian width there and the w*log(w) shape at 0.
    k = np.arange(-3, math.ceil(math.log2(max(_TAIL, 1.0 / tau))) + 1)
    steps = tau * np.exp2(k)
    edges = np.concatenate(([0.0, 1.0], -steps, steps, 1.0 - steps, 1.0 + steps))
    edges = np.unique(np.clip(edges, -_TAIL * tau, 1.0 + _TAIL * tau))
    mid = 0.5 * (edges[1:] + edges[:-1])
    half = 0.5 * (edges[1:] - edges[:-1])
    y = (mid[:, None] + half[:, None] * _GL_NODES).ravel()
    weights = (half[:, None] * _GL_WEIGHTS).ravel()
    f = _unit_mixture_density(y, tau)
    positive = f > 0.0
    integrand = np.where(positive, -f * np.log2(np.where(positive, f, 1.0)), 0.0)
    return max(float(weights @ integrand) - _UNIT_PRIOR_ENTROPY, 0.0)


def _entropy_gap(tau: NDArray[np.float64]) -> NDArray[np.float64]:
    """_unit_entropy_gap over an array, one quadrature per distinct value."""
    distinct, inverse = np.unique(tau, return_inverse=True)
    gaps = np.array([_unit_entropy_gap(float(t)) for t in distinct])
    return gaps[inverse].reshape(tau.shape)


def prior_entropy_bits(l0: ArrayLike) -> FloatOrArray:
    """Differential entropy h(W) in bits of the density 2w/l0^2 on [0, l0] (eq 19)."""
    (l0,) = _checked(l0=l0)
    # eq 39 is 1/2 - ln(2/l0) in nats (erratum 2): divide by ln 2.
    return _out((0.5 - np.log(2.0 / l0)) / _LN2)


def clarke_mutual_information(n: ArrayLike, sigma: ArrayLike, l0: ArrayLike) -> FloatOrArray:
    """Clarke's asymptotic I(W;X^n) in bits, eq 37 with d = 1 and one sample's Fisher 1/sigma^2."""
    n, sigma, l0 = _checked(n=n, sigma=sigma, l0=l0)
    # 1/2 log(n/(2 pi e)) + h(W) + 1/2 log(1/sigma^2) = h(W) - h(N(0, sigma^2/n)).
    with np.errstate(divide="ignore"):
        noise_entropy = 0.5 * np.log2(_TWO_PI_E * sigma**2 / n)
    return _out(prior_entropy_bits(l0) - noise_entropy)


def mutual_information_sample_mean(n: ArrayLike, sigma: ArrayLike, l0: ArrayLike) -> FloatOrArray:
    """I(W;X^n) = I(W;Xbar) in bits, exact up to quadrature error (below 1e-12 bits).

    The sample mean is sufficient and Xbar | W=w ~ N(w, sigma^2/n), so
    I = h(Xbar) - 1/2 log2(2 pi e sigma^2/n); h(Xbar) is integrated numerically from the closed
    form of the mixture density. I depends on tau = sigma/(sqrt(n) l0) only.
    """
    n, sigma, l0 = _checked(n=n, sigma=sigma, l0=l0)
    tau = sigma / (np.sqrt(n) * l0)
    with np.errstate(divide="ignore"):
        noise_entropy = 0.5 * np.log2(_TWO_PI_E * tau**2)
    # Rounding can leave about -1e-14 for very wide noise; I >= 0.
    return _out(np.maximum(_UNIT_PRIOR_ENTROPY + _entropy_gap(tau) - noise_entropy, 0.0))


def published_measurement_information(
    n: ArrayLike, sigma: ArrayLike, l0: ArrayLike
) -> FloatOrArray:
    """The paper's estimate of I(W;X^n) (eq 43, first term of eq 63), as printed."""
    n, sigma, l0 = _checked(n=n, sigma=sigma, l0=l0)
    with np.errstate(divide="ignore"):
        return _out(np.log2(n * l0 / (2.0 * sigma)) + 0.5 - 0.5 * np.log2(_TWO_PI_E))


def paper_sdpi_eta(n: ArrayLike, sigma: ArrayLike, l0: ArrayLike) -> FloatOrArray:
    """The paper's SDPI constant eta = 1 - alpha, alpha = exp(-n l0^2/(2 sigma^2)) (eq 61, 62)."""
    n, sigma, l0 = _checked(n=n, sigma=sigma, l0=l0)
    with np.errstate(divide="ignore"):
        return _out(-np.expm1(-n * l0**2 / (2.0 * sigma**2)))


def quantization_information(
    n: ArrayLike, sigma: ArrayLike, b: ArrayLike, l0: ArrayLike
) -> FloatOrArray:
    """The paper's quantisation cap on I(W;V): eta*b (eq 36, second term of eq 63)."""
    n, sigma, b, l0 = _checked(n=n, sigma=sigma, b=b, l0=l0)
    return _out(paper_sdpi_eta(n, sigma, l0) * b)


def theorem1(n: ArrayLike, sigma: ArrayLike, b: ArrayLike, l0: ArrayLike) -> FloatOrArray:
    """Theorem 1 (eq 24) exactly as published: the paper's lower bound on the formation bias."""
    n, sigma, b, l0 = _checked(n=n, sigma=sigma, b=b, l0=l0)
    # max{2^-x, 2^-y} = 2^-min{x, y}
    information = np.minimum(
        published_measurement_information(n, sigma, l0),
        quantization_information(n, sigma, b, l0),
    )
    return _out(l0 / (2.0 * math.e) * np.exp2(-information))


def corrected_bound(n: ArrayLike, sigma: ArrayLike, b: ArrayLike, l0: ArrayLike) -> FloatOrArray:
    """Theorem 1 with the errata fixed: 1/(2e) 2^-(min{I(W;Xbar), b} - h(W)).

    Xu-Raginsky for a real W, d = q = 1 (eq 26, unconditional, h(W) kept), with
    I(W;V) <= min{I(W;X^n), H(V)} and H(V) <= b (eq 36 with eta = 1; see docs/bounds.md for why
    the paper's eta is not used).
    """
    n, sigma, b, l0 = _checked(n=n, sigma=sigma, b=b, l0=l0)
    information = np.minimum(mutual_information_sample_mean(n, sigma, l0), b)
    return _out(np.exp2(prior_entropy_bits(l0) - information) / (2.0 * math.e))
