"""Tests for gcs.evaluation.bounds: hand-computed values, rates, the numerical I(W;Xbar),
refusals."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy import integrate
from scipy.special import ndtr

from gcs.evaluation import bounds

E = math.e
L0 = 120.0
B_FIG12 = math.log2(200)  # n_r = 200 rings: b = 7.64 (eq 22)


def prior_entropy_by_hand(l0: float) -> float:
    """eq 39 (nats) in bits."""
    return (0.5 - math.log(2.0 / l0)) / math.log(2.0)


def theorem1_by_hand(n: float, sigma: float, b: float, l0: float) -> float:
    """eq 24 term by term."""
    measurement = math.log2(n * l0 / (2 * sigma)) + 0.5 - 0.5 * math.log2(2 * math.pi * E)
    quantization = (1 - math.exp(-n * l0**2 / (2 * sigma**2))) * b
    return l0 / (2 * E) * max(2.0**-measurement, 2.0**-quantization)


def _neg_q_log2_q(u: float) -> float:
    q = ndtr(-u)
    return -q * math.log2(q) if q > 0 else 0.0


# First-order growth of h(W + tau Z) over h(W) for the unit prior, in bits per unit tau: the
# jump of height 2 at w = 1, smoothed, adds tau * integral of -2 Q(u) log2 Q(u) du.
KAPPA = 2 * integrate.quad(_neg_q_log2_q, -40, 40, points=[0], limit=200)[0]


def corrected_by_hand(n: float, sigma: float, b: float, l0: float) -> float:
    """1/(2e) 2^(h(W) - min(I, b)), with I = h(W) - h(noise) + kappa*tau to first order."""
    h_w = prior_entropy_by_hand(l0)
    s = sigma / math.sqrt(n)
    information = h_w - 0.5 * math.log2(2 * math.pi * E * s**2) + KAPPA * s / l0
    return 2.0 ** (h_w - min(information, b)) / (2 * E)


def mutual_information_by_nested_quad(n: float, sigma: float, l0: float) -> float:
    """I(W;Xbar) = h(Xbar) - h(Xbar|W), the mixture density itself a quadrature over w."""
    s = sigma / math.sqrt(n)

    def density(x: float) -> float:
        def integrand(w: float) -> float:
            gauss = math.exp(-0.5 * ((x - w) / s) ** 2) / (s * math.sqrt(2 * math.pi))
            return 2 * w / l0**2 * gauss

        return integrate.quad(integrand, 0, l0, epsabs=0, epsrel=1e-13)[0]

    def neg_f_log_f(x: float) -> float:
        f = density(x)
        return -f * math.log2(f) if f > 0 else 0.0

    h_mean = integrate.quad(
        neg_f_log_f, -12 * s, l0 + 12 * s, points=[0, l0], epsabs=1e-13, epsrel=1e-13, limit=200
    )[0]
    return h_mean - 0.5 * math.log2(2 * math.pi * E * s**2)


def log_log_slope(x: np.ndarray, y: np.ndarray) -> float:
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


# --- Theorem 1 as published --------------------------------------------------------------


def test_theorem1_worked_example() -> None:
    # n=10, sigma=2, b=7.64, l0=120, by hand:
    # measurement exponent log2(300) + 1/2 - 1/2 log2(2 pi e) = 8.22882 - 1.54710 = 6.68172
    # quantisation exponent (1 - e^-36000) * 7.64 = 7.64
    # bound 120/(2e) * 2^-6.68172 = 22.0728 * 0.0097409 = 0.21501
    measurement = math.log2(300) + 0.5 - 0.5 * math.log2(2 * math.pi * E)
    assert measurement == pytest.approx(6.68172, abs=1e-5)
    assert bounds.published_measurement_information(10, 2, L0) == pytest.approx(measurement)
    assert bounds.quantization_information(10, 2, 7.64, L0) == 7.64
    assert bounds.theorem1(10, 2, 7.64, L0) == pytest.approx(0.2150095, rel=1e-6)
    assert bounds.theorem1(10, 2, 7.64, L0) == pytest.approx(
        L0 / (2 * E) * 2.0**-measurement, rel=1e-12
    )


def test_theorem1_quantisation_limited_example() -> None:
    # n=60: measurement exponent log2(1800) - 1.54710 = 9.2668 > 7.64, so 120/(2e) 2^-7.64.
    assert bounds.theorem1(60, 2, 7.64, L0) == pytest.approx(L0 / (2 * E) * 2.0**-7.64)
    assert bounds.theorem1(60, 2, 7.64, L0) == pytest.approx(0.110659, rel=1e-5)


@pytest.mark.parametrize(
    ("n", "sigma", "b"),
    [(n, 2.0, B_FIG12) for n in range(1, 61)]  # Fig 12a
    + [(10, sigma, B_FIG12) for sigma in np.arange(0.1, 1.31, 0.1)]  # Fig 12b
    + [(10, 0.01, math.log2(n_r)) for n_r in range(50, 201, 10)],  # Fig 12c
)
def test_theorem1_at_fig12_settings(n: float, sigma: float, b: float) -> None:
    assert bounds.theorem1(n, sigma, b, L0) == pytest.approx(
        theorem1_by_hand(n, sigma, b, L0), rel=1e-12
    )


def test_theorem1_falls_like_one_over_n() -> None:
    n = np.arange(1, 16)  # measurement-limited up to n = 19 with sigma=2, b=7.64
    assert log_log_slope(n, bounds.theorem1(n, 2.0, B_FIG12, L0)) == pytest.approx(-1, abs=1e-9)


# --- pieces of the corrected bound ---------------------------------------------------------


@pytest.mark.parametrize("l0", [0.5, 1.0, 2.0, 120.0])
def test_prior_entropy_matches_quadrature(l0: float) -> None:
    def integrand(w: float) -> float:
        p = 2 * w / l0**2
        return -p * math.log2(p) if w > 0 else 0.0

    numeric = integrate.quad(integrand, 0, l0, epsabs=1e-14)[0]
    assert bounds.prior_entropy_bits(l0) == pytest.approx(numeric, abs=1e-12)
    assert bounds.prior_entropy_bits(l0) == pytest.approx(prior_entropy_by_hand(l0))


def test_clarke_formula_by_hand() -> None:
    # eq 37, d=1, J = 1/sigma^2: 1/2 log2(n/(2 pi e)) + h(W) + 1/2 log2(1/sigma^2)
    n, sigma = 10, 2.0
    by_hand = (
        0.5 * math.log2(n / (2 * math.pi * E))
        + prior_entropy_by_hand(L0)
        + 0.5 * math.log2(1 / sigma**2)
    )
    assert bounds.clarke_mutual_information(n, sigma, L0) == pytest.approx(by_hand, rel=1e-13)


@pytest.mark.parametrize(
    ("n", "sigma", "l0"),
    # tau = sigma/(sqrt(n) l0) = 0.018, 0.3, 0.67, 3, 30: both density branches (tau > 1).
    [(2, 1.0, 40.0), (4, 6.0, 10.0), (1, 2.0, 3.0), (1, 3.0, 1.0), (1, 30.0, 1.0)],
)
def test_mutual_information_matches_nested_quadrature(n: float, sigma: float, l0: float) -> None:
    assert bounds.mutual_information_sample_mean(n, sigma, l0) == pytest.approx(
        mutual_information_by_nested_quad(n, sigma, l0), abs=1e-10
    )


def test_mutual_information_approaches_clarke() -> None:
    # sigma=0.01, n=10, l0=120: n l0^2 / sigma^2 = 1.4e9, within 1e-4 bits of Clarke.
    for n, sigma in [(10, 0.01), (50, 0.1), (200, 0.01), (60, 0.2)]:
        numeric = bounds.mutual_information_sample_mean(n, sigma, L0)
        clarke = bounds.clarke_mutual_information(n, sigma, L0)
        assert 0 < numeric - clarke < 1e-3


@pytest.mark.parametrize("tau", [1e-6, 1e-5, 1e-4])
def test_mutual_information_first_order_correction(tau: float) -> None:
    # h(Xbar) - h(W) = KAPPA * tau + O(tau^2): tests the quadrature to ~1e-9 bits.
    sigma = tau * L0 * math.sqrt(10)
    gap = bounds.mutual_information_sample_mean(10, sigma, L0) - bounds.clarke_mutual_information(
        10, sigma, L0
    )
    assert gap == pytest.approx(KAPPA * tau, rel=2e-3)


def test_mutual_information_tiny_sigma_without_warnings() -> None:
    with np.errstate(all="raise"):
        for sigma in [1e-3, 1e-6, 1e-9, 1e-14]:
            numeric = bounds.mutual_information_sample_mean(200, sigma, L0)
            clarke = bounds.clarke_mutual_information(200, sigma, L0)
            assert numeric == pytest.approx(clarke, abs=2 * KAPPA * sigma / L0 + 1e-12)


def test_mutual_information_wide_noise_matches_small_signal_limit() -> None:
    # tau >> 1: I -> Var(W) / (2 s^2 ln 2), Var(W) = l0^2/18 for the density 2w/l0^2.
    for sigma in [1e2, 1e3, 1e4]:
        limit = 1 / (18 * sigma**2 * 2 * math.log(2))
        assert bounds.mutual_information_sample_mean(1, sigma, 1.0) == pytest.approx(
            limit, rel=1e-3
        )


sigmas = st.floats(min_value=1e-3, max_value=100.0)
ns = st.floats(min_value=1.0, max_value=1000.0)
l0s = st.floats(min_value=0.1, max_value=1000.0)
bits = st.floats(min_value=0.5, max_value=20.0)


@given(n=ns, sigma=sigmas, l0=l0s)
def test_mutual_information_between_clarke_and_gaussian_bound(
    n: float, sigma: float, l0: float
) -> None:
    # h(W) <= h(Xbar) <= h(Gaussian of the same variance), Var(Xbar) = l0^2/18 + sigma^2/n.
    numeric = bounds.mutual_information_sample_mean(n, sigma, l0)
    gaussian = 0.5 * math.log2(1 + n * l0**2 / (18 * sigma**2))
    assert numeric >= 0
    assert numeric >= bounds.clarke_mutual_information(n, sigma, l0) - 1e-12
    assert numeric <= gaussian + 1e-12


@given(n=st.lists(ns, min_size=2, max_size=2), sigma=sigmas, l0=l0s)
def test_mutual_information_increases_with_n(n: list[float], sigma: float, l0: float) -> None:
    low, high = sorted(n)
    assert (
        bounds.mutual_information_sample_mean(low, sigma, l0)
        <= bounds.mutual_information_sample_mean(high, sigma, l0) + 1e-12
    )


@given(n=ns, sigma=st.lists(sigmas, min_size=2, max_size=2), l0=l0s)
def test_mutual_information_decreases_with_sigma(n: float, sigma: list[float], l0: float) -> None:
    low, high = sorted(sigma)
    assert (
        bounds.mutual_information_sample_mean(n, low, l0)
        >= bounds.mutual_information_sample_mean(n, high, l0) - 1e-12
    )


# --- the corrected bound -------------------------------------------------------------------


@pytest.mark.parametrize("n_r", [50, 64, 100, 150, 200])
def test_corrected_quantisation_limited_by_hand(n_r: int) -> None:
    # Fig 12c: sigma=0.01, n=10: I(W;Xbar) = 12.9 bits > b, so 1/(2e) 2^(h(W) - b), with
    # h(W) = (1/2 + ln 60)/ln 2 = 6.62808 bits; n_r=50: 2^(6.62808 - 5.64386)/(2e) = 0.36390.
    b = math.log2(n_r)
    expected = 2.0 ** (prior_entropy_by_hand(L0) - b) / (2 * E)
    assert bounds.corrected_bound(10, 0.01, b, L0) == pytest.approx(expected, rel=1e-12)
    if n_r == 50:
        assert expected == pytest.approx(0.36390, rel=1e-4)


@pytest.mark.parametrize(
    ("n", "sigma"),
    [(n, 2.0) for n in range(1, 61)] + [(10, sigma) for sigma in np.arange(0.1, 1.31, 0.1)],
)
def test_corrected_at_fig12_settings(n: float, sigma: float) -> None:
    # corrected_by_hand drops the O(tau^2) part of h(Xbar) - h(W): about 2e-3 bits at n=1.
    assert bounds.corrected_bound(n, sigma, B_FIG12, L0) == pytest.approx(
        corrected_by_hand(n, sigma, B_FIG12, L0), rel=2e-3
    )


def test_corrected_measurement_limited_is_about_0_76_sigma_over_sqrt_n() -> None:
    # 1/(2e) 2^(h(W) - h(W) + h(noise)) = sqrt(2 pi e)/(2e) sigma/sqrt(n) = 0.76017 sigma/sqrt(n),
    # less a factor 2^-(KAPPA tau); n=10, sigma=2, tau = 0.0052705:
    # 0.76017 * 0.63246 * 2^-0.01374 = 0.47619.
    assert math.sqrt(math.pi / (2 * E)) == pytest.approx(0.76017, abs=1e-5)
    assert bounds.corrected_bound(10, 2.0, B_FIG12, L0) == pytest.approx(0.4762, abs=1e-3)


def test_corrected_falls_like_one_over_sqrt_n() -> None:
    n = np.arange(1, 61)
    assert log_log_slope(n, bounds.corrected_bound(n, 2.0, B_FIG12, L0)) == pytest.approx(
        -0.5, abs=0.01
    )


@given(n=st.lists(ns, min_size=2, max_size=2), sigma=sigmas, b=bits, l0=l0s)
def test_corrected_falls_with_n(n: list[float], sigma: float, b: float, l0: float) -> None:
    low, high = sorted(n)
    assert bounds.corrected_bound(high, sigma, b, l0) <= bounds.corrected_bound(
        low, sigma, b, l0
    ) * (1 + 1e-12)


@given(n=ns, sigma=sigmas, b=st.lists(bits, min_size=2, max_size=2), l0=l0s)
def test_corrected_falls_with_b(n: float, sigma: float, b: list[float], l0: float) -> None:
    low, high = sorted(b)
    assert bounds.corrected_bound(n, sigma, high, l0) <= bounds.corrected_bound(
        n, sigma, low, l0
    ) * (1 + 1e-12)


@given(n=ns, sigma=st.lists(sigmas, min_size=2, max_size=2), b=bits, l0=l0s)
def test_corrected_rises_with_sigma(n: float, sigma: list[float], b: float, l0: float) -> None:
    low, high = sorted(sigma)
    assert bounds.corrected_bound(n, high, b, l0) >= bounds.corrected_bound(n, low, b, l0) * (
        1 - 1e-12
    )


def test_corrected_strictly_monotone_where_each_term_binds() -> None:
    by_n = bounds.corrected_bound(np.arange(1, 61), 2.0, B_FIG12, L0)
    assert np.all(np.diff(by_n) < 0)
    by_sigma = bounds.corrected_bound(10, np.linspace(0.5, 1.3, 9), B_FIG12, L0)
    assert np.all(np.diff(by_sigma) > 0)
    by_b = bounds.corrected_bound(10, 0.01, np.log2(np.arange(50, 201, 10)), L0)
    assert np.all(np.diff(by_b) < 0)


# --- sigma = 0, arrays, refusals, speed ----------------------------------------------------


def test_sigma_zero_leaves_only_the_quantisation_term() -> None:
    assert bounds.mutual_information_sample_mean(5, 0.0, L0) == math.inf
    assert bounds.clarke_mutual_information(5, 0.0, L0) == math.inf
    assert bounds.paper_sdpi_eta(5, 0.0, L0) == 1.0
    assert bounds.theorem1(5, 0.0, 7.0, L0) == pytest.approx(L0 / (2 * E) * 2.0**-7)
    assert bounds.corrected_bound(5, 0.0, 7.0, L0) == pytest.approx(
        2.0 ** (prior_entropy_by_hand(L0) - 7) / (2 * E)
    )


def test_arrays_broadcast_and_scalars_give_floats() -> None:
    n = np.array([1, 10, 60])[:, None]
    sigma = np.array([0.0, 0.5, 2.0])
    for function in (bounds.theorem1, bounds.corrected_bound):
        values = function(n, sigma, B_FIG12, L0)
        assert values.shape == (3, 3)
        for i in range(3):
            for j in range(3):
                scalar = function(int(n[i, 0]), float(sigma[j]), B_FIG12, L0)
                assert isinstance(scalar, float)
                assert values[i, j] == pytest.approx(scalar, rel=1e-15)


BAD = {
    "n": [0, 0.5, -1, math.nan, math.inf],
    "sigma": [-1e-9, -2, math.nan, math.inf],
    "b": [0, -1, math.nan, math.inf],
    "l0": [0, -120, math.nan, math.inf],
}
GOOD = {"n": 10, "sigma": 2.0, "b": 7.64, "l0": 120.0}
FUNCTIONS = {
    bounds.theorem1: ("n", "sigma", "b", "l0"),
    bounds.corrected_bound: ("n", "sigma", "b", "l0"),
    bounds.quantization_information: ("n", "sigma", "b", "l0"),
    bounds.mutual_information_sample_mean: ("n", "sigma", "l0"),
    bounds.clarke_mutual_information: ("n", "sigma", "l0"),
    bounds.published_measurement_information: ("n", "sigma", "l0"),
    bounds.paper_sdpi_eta: ("n", "sigma", "l0"),
    bounds.prior_entropy_bits: ("l0",),
}


@pytest.mark.parametrize(
    ("function", "name", "bad"),
    [
        (function, name, bad)
        for function, names in FUNCTIONS.items()
        for name in names
        for bad in BAD[name]
    ],
)
def test_refuses_nonsense_naming_the_parameter(function, name: str, bad: float) -> None:
    kwargs = {key: GOOD[key] for key in FUNCTIONS[function]}
    kwargs[name] = bad
    with pytest.raises(ValueError, match=rf"^{name} "):
        function(**kwargs)


def test_refuses_one_bad_element_in_an_array() -> None:
    with pytest.raises(ValueError, match="^sigma "):
        bounds.corrected_bound(10, [1.0, -1.0], 7.64, 120)
