"""The adaptation laws on synthetic data (forceqp.adaptation): registry, convergence under
excitation, boundedness without it, the projection, the Lyapunov / closed-form identities each
law's docstring states, and independent batch or plain-numpy twins."""

import math

import numpy as np
import pytest

from forceqp.errors import ScenarioError

from forceqp import adaptation
from forceqp.adaptation import LawGains
from forceqp.adaptation.rls import RESET_MIN_N

#: The laws issue 13 asks for, written out here.
LAWS = ["chapter", "normalized", "rls"]
DT = 1e-3
W_TRUE = np.array([5000.0, 20.0])
LO, HI = np.array([100.0, 0.5]), np.array([1e6, 1e4])


def gains(m=2, gamma=(1e8, 6.4e5), p0=(1e9, 1e4), memory=0.5):
    """Γ balanced so that ηᵀΓη is alike along each entry for the η below (the normalised law
    divides by the sum: a far larger entry would slow the others)."""
    g = np.array(gamma[:m] + (1600.0,) * (m - 2), float)
    p = np.array(p0[:m] + (1e9 * 0.05**2,) * (m - 2), float)
    return LawGains(g, p, memory)


def force_law(name, w0=(4500.0, 15.0), lo=LO, hi=HI, g=None):
    return adaptation.get(name).force(np.array(w0, float), lo, hi, g or gains(len(w0)))


def exciting_eta(k):
    return np.array([0.004 + 0.003 * math.sin(0.013 * k), 0.05 * math.cos(0.071 * k)])


def test_registry_lists_the_three_laws_with_one_line_each():
    av = adaptation.available()
    assert list(av) == LAWS
    for name, text in av.items():
        assert text and "\n" not in text
        law = adaptation.get(name)
        assert law.force.name == name and law.params.name == name
    with pytest.raises(ValueError, match="chapter, normalized, rls"):
        adaptation.get("lms")


def test_with_law_overrides_the_scenario():
    from forceqp.scenario import load_scenario

    sc = load_scenario("circle")
    assert sc.controller.adaptation == "chapter"
    assert sc.with_law("rls").controller.adaptation == "rls"
    assert sc.with_law(None) is sc
    with pytest.raises(ScenarioError, match="controller.adaptation.*chapter, normalized, rls"):
        sc.with_law("nope")


@pytest.mark.parametrize("law", LAWS)
def test_force_law_converges_on_exciting_data(law):
    fl = force_law(law)
    for k in range(20000):
        eta = exciting_eta(k)
        fl.update(eta, float(W_TRUE @ eta), DT)
    np.testing.assert_allclose(fl.W, W_TRUE, rtol=1e-4)


@pytest.mark.parametrize("law", LAWS)
def test_force_law_with_offset_converges_on_exciting_data(law):
    """F = k(s_nom + δ) + c ṡ = [s_nom, ṡ, 1]·[k, c, kδ] (the controller's offset regression)."""
    truth = np.array([5000.0, 20.0, 5000.0 * -0.02])
    fl = force_law(law, (4500.0, 15.0, 0.0), np.array([100.0, 0.5, -1e5]),
                   np.array([1e6, 1e4, 1e5]), gains(3, memory=0.05))
    rng = np.random.default_rng(5)
    eta = np.ones(3)
    for k in range(20000):  # a new direction every step (slow signals would do, more slowly)
        eta[0], eta[1] = rng.uniform(0.001, 0.007), rng.normal(0.0, 0.05)
        fl.update(eta, float(truth @ eta), DT)
    np.testing.assert_allclose(fl.W, truth, rtol=1e-3)


@pytest.mark.parametrize("law", LAWS)
def test_force_law_does_not_move_without_excitation(law):
    """η = [s, 0] (rank one, the steady contact): the damping entry gets no information and
    stays where it is, even with a noisy reading; η = 0: nothing moves at all."""
    rng = np.random.default_rng(0)
    fl = force_law(law)
    eta = np.array([0.004, 0.0])
    for _ in range(20000):
        fl.update(eta, float(W_TRUE @ eta) + 0.5 * rng.standard_normal(), DT)
    assert fl.W[1] == 15.0
    assert abs(fl.W[0] - 5000.0) < 500.0  # the excited entry is estimated (noise: ±0.5 N / 4 mm)
    w = fl.W.copy()
    for _ in range(1000):
        fl.update(np.zeros(2), 7.0, DT)
    np.testing.assert_array_equal(fl.W, w)


def test_rls_covariance_stays_bounded_without_excitation():
    """P₀ ⪰ P ⪰ P₀/(1 + max|φ̃|²/(1 − λ)) in the scaled coordinates (rls docstring): with a
    rank-one regressor the unexcited direction stays at P₀ (plain forgetting would multiply
    it by 1/λ per step: ~e^{40} here), the excited one above its floor."""
    fl = force_law("rls")
    eta = np.array([0.004, 0.0])
    for _ in range(20000):
        fl.update(eta, float(W_TRUE @ eta), DT)
    lam = math.exp(-DT / 0.5)
    phi2 = (math.sqrt(1e9) * 0.004) ** 2
    ev = np.linalg.eigvalsh(fl.R)  # scaled information matrix R̃ = P̃⁻¹
    assert ev.min() >= 1.0 - 1e-12
    assert ev.max() <= 1.0 + phi2 / (1.0 - lam) + 1e-6
    P = fl.covariance
    assert P[1, 1] == pytest.approx(1e4, rel=1e-9)  # the damping direction at P₀, not above
    assert P[0, 0] < 1e9 * 1e-3                      # the stiffness direction informed


@pytest.mark.parametrize("law", LAWS)
def test_projection_keeps_the_estimates_in_their_ranges(law):
    fl = force_law(law)
    for k in range(500):
        fl.update(np.array([0.0, 1.0]), -1e6, DT)  # drives K̂d towards −∞
    assert fl.W[1] == 0.5 and fl.W[0] > 0
    for k in range(500):
        fl.update(np.array([1.0, 1.0]), 1e12, DT)  # and everything towards +∞
    np.testing.assert_array_equal(fl.W, HI)


@pytest.mark.parametrize("law", ["chapter", "normalized"])
def test_gradient_laws_decrease_their_lyapunov_function(law):
    """V = ½W̃ᵀΓ⁻¹W̃ is non-increasing step by step on consistent data (both docstrings)."""
    g = gains(2, gamma=(5000.0, 3000.0))
    fl = force_law(law, g=g)
    v_prev = math.inf
    for k in range(5000):
        eta = exciting_eta(k) * (1.0 if k % 2 else 100.0)  # an impact-sized η every other step
        fl.update(eta, float(W_TRUE @ eta), DT)
        e = fl.W - W_TRUE
        v = 0.5 * float(e @ (e / g.gamma))
        assert v <= v_prev + 1e-12
        v_prev = v


def test_normalized_rate_is_independent_of_the_scale_of_eta():
    """With η frozen the prediction error decays by e^{−dt c/(1 + T c)}, c = ηᵀΓη: the rate
    → 1/T however large η is (the chapter's law would decay at the rate c)."""
    T = 0.5
    for scale in (1.0, 10.0, 1000.0):
        fl = force_law("normalized", g=gains(2, memory=T))
        eta = np.array([0.004, 0.01]) * scale
        F = float(W_TRUE @ eta)
        e0 = float(fl.W @ eta) - F
        fl.update(eta, F, DT)
        e1 = float(fl.W @ eta) - F
        c = float(eta @ (fl.gamma * eta))
        assert e1 / e0 == pytest.approx(math.exp(-DT * c / (1.0 + T * c)), rel=1e-9)
        assert e1 / e0 > math.exp(-DT / T) - 1e-12  # never faster than 1/T


def test_rls_equals_its_batch_least_squares():
    """Unrolled, the rls force law (stabilised forgetting, docstring) is the weighted ridge
    regression θ_k = (R₀ + Σ λ^{k−j}φφᵀ)⁻¹(R₀θ₀ + Σ λ^{k−j}φ y), R₀ = P₀⁻¹: checked against
    numpy's solve on noisy data (no projection active, no reset)."""
    rng = np.random.default_rng(3)
    fl = force_law("rls")
    lam = math.exp(-DT / 0.5)
    R0 = np.diag(1.0 / np.array([1e9, 1e4]))
    A, b = R0.copy(), R0 @ np.array([4500.0, 15.0])
    for k in range(3000):
        eta = exciting_eta(k)
        y = float(W_TRUE @ eta) + 0.2 * rng.standard_normal()
        fl.update(eta, y, DT)
        A = lam * A + (1 - lam) * R0 + np.outer(eta, eta)
        b = lam * b + (1 - lam) * R0 @ np.array([4500.0, 15.0]) + eta * y
        if k in (0, 1, 10, 2999):
            np.testing.assert_allclose(fl.W, np.linalg.solve(A, b), rtol=1e-7)
    assert fl.resets == 0


def test_rls_resets_on_a_contact_change_and_reidentifies():
    """A ×4 stiffness step: the prediction error exceeds the reset rule, P returns to P₀, the
    prior moves to the current estimate, and the new stiffness is identified within a few
    steps (plain forgetting would need several memory times)."""
    fl = force_law("rls")
    new = np.array([20000.0, 20.0])
    for k in range(2000):
        eta = exciting_eta(k)
        fl.update(eta, float(W_TRUE @ eta), DT)
    assert fl.resets == 0
    for k in range(2000, 2010):
        eta = exciting_eta(k)
        fl.update(eta, float(new @ eta), DT)
    assert fl.resets >= 1
    assert fl.W[0] == pytest.approx(new[0], rel=1e-3)
    assert fl.W[1] == pytest.approx(new[1], rel=1e-2)
    # small errors (noise) never reset
    fl2 = force_law("rls")
    eta = exciting_eta(5)
    fl2.update(eta, float(fl2.W @ eta) + 0.9 * RESET_MIN_N, DT)
    assert fl2.resets == 0


@pytest.mark.parametrize("force", [8.0, 20.0, -20.0])
def test_rls_reset_rule_relative_half(force):
    """|e| > max(RESET_MIN_N, RESET_FRACTION·|F|) resets: with RESET_MIN_N < |e| the relative
    half decides, |e| just below ½|F| keeps the information, just above resets it (R̃ ← I, the
    prior ← Ŵ before the step). The reset step against a numpy twin of the module docstring's
    recursion in scaled coordinates."""
    from forceqp.adaptation.rls import RESET_FRACTION

    eta = np.array([0.004, 0.01])
    for frac, expected in ((0.95, 0), (1.05, 1)):
        e = frac * RESET_FRACTION * abs(force)
        assert e > RESET_MIN_N  # the absolute half is passed: the relative half decides
        fl = force_law("rls")
        for k in range(50):  # some information in R̃ (consistent data: no reset)
            ek = exciting_eta(k)
            fl.update(ek, float(fl.W @ ek), DT)
        assert fl.resets == 0
        W_before, R_before, prior_before = fl.W.copy(), fl.R.copy(), fl.prior.copy()
        # η scaled so that the prediction ηᵀŴ is the reading y = F less e (with F's sign)
        y = force
        eta_k = eta * (y - math.copysign(e, y)) / float(W_before @ eta)
        fl.update(eta_k, y, DT)
        assert fl.resets == expected, (frac, force)
        lam = math.exp(-DT / 0.5)
        R0 = np.eye(2) if expected else R_before
        prior = W_before if expected else prior_before
        D = np.sqrt(np.array([1e9, 1e4]))
        phi = D * eta_k
        R = lam * R0 + (1 - lam) * np.eye(2) + np.outer(phi, phi)
        g = phi * (y - float(eta_k @ W_before)) + (1 - lam) * (prior - W_before) / D
        np.testing.assert_allclose(fl.R, R, rtol=1e-12)
        np.testing.assert_allclose(fl.W, W_before + D * np.linalg.solve(R, g), rtol=1e-9)
        np.testing.assert_array_equal(fl.prior, prior)


# -- kinematic parameters ---------------------------------------------------------------


def _param_law(law, a0=(0.36, 0.40, 0.42, 0.25)):
    p = len(a0)
    return adaptation.get(law).params(np.array(a0), np.full(p, 0.05), np.full(p, 1.0),
                                      LawGains(np.full(p, 100.0), np.full(p, 0.95**2), 0.5))


@pytest.mark.parametrize("law", LAWS)
def test_param_law_converges_on_exciting_data(law):
    from forceqp.robots import IiwaKinematics

    kin = IiwaKinematics()
    rng = np.random.default_rng(1)
    a_true = np.array([0.36, 0.42, 0.40, 0.26])
    pl = _param_law(law)
    assert pl.a.shape == (kin.n_params,)
    for _ in range(3000):
        Y = kin.regressor_at(rng.uniform(-2, 2, 7), rng.normal(size=7))
        pl.update(Y, Y @ a_true, 1e-2)
    assert pl.a[0] == 0.36  # D1 does not enter J: unobservable, never moved
    np.testing.assert_allclose(pl.a[1:], a_true[1:], atol=1e-6)


@pytest.mark.parametrize("law", LAWS)
def test_param_law_without_excitation_and_projection(law):
    pl = _param_law(law)
    a0 = pl.a.copy()
    for _ in range(5000):
        pl.update(np.zeros((3, 4)), np.zeros(3), DT)  # the arm at rest
    np.testing.assert_array_equal(pl.a, a0)
    if law == "rls":
        assert np.linalg.eigvalsh(pl.R).min() >= 1.0 - 1e-12  # P ⪯ P₀: no wind-up
    Y = np.zeros((3, 4))
    Y[0, 1] = 1.0
    for _ in range(2000):
        pl.update(Y, np.array([-50.0, 0.0, 0.0]), DT)  # asks for D3 < 0
    assert pl.a[1] == 0.05


def test_param_law_count_is_the_models():
    """Five parameters (a model with n_params = 5): every law sizes itself from the estimate."""
    rng = np.random.default_rng(2)
    truth = np.array([0.3, 0.5, 0.2, 0.4, 0.6])
    for law in LAWS:
        pl = _param_law(law, (0.35,) * 5)
        for _ in range(4000):
            Y = rng.normal(size=(3, 5))
            pl.update(Y, Y @ truth, 1e-2)
        np.testing.assert_allclose(pl.a, truth, atol=1e-5, err_msg=law)


def test_rls_param_law_equals_a_plain_numpy_twin():
    rng = np.random.default_rng(4)
    pl = _param_law("rls")
    lam = math.exp(-DT / 0.5)
    D = np.full(4, 0.95)
    R = np.eye(4)
    a = pl.a.copy()
    for _ in range(200):
        Y = rng.normal(size=(3, 4)) * 0.3
        xdot = Y @ np.array([0.36, 0.42, 0.40, 0.26]) + 1e-3 * rng.normal(size=3)
        pl.update(Y, xdot, DT)
        Yt = Y * D
        R = lam * R + (1 - lam) * np.eye(4) + Yt.T @ Yt
        a = np.clip(a + D * np.linalg.solve(R, Yt.T @ (xdot - Y @ a)), 0.05, 1.0)
    np.testing.assert_allclose(pl.a, a, rtol=1e-10)


@pytest.mark.parametrize("law", ["chapter", "normalized"])
def test_gradient_param_laws_are_the_exact_flow(law):
    """One step equals the exact solution of dâ/dt = −Γ'Yᵀ(Yâ − ẋ) over dt (Y, ẋ frozen) from
    scipy's matrix exponential, Γ' = Γ (chapter) or Γ/(1 + T tr(YΓYᵀ)) (normalized)."""
    from scipy.linalg import expm

    rng = np.random.default_rng(6)
    T, dt = 0.5, 0.02
    checked = 0
    for _ in range(5):
        pl = _param_law(law)
        a0 = pl.a.copy()
        Y = rng.normal(size=(3, 4))
        xdot = Y @ np.array([0.36, 0.42, 0.40, 0.26]) + 0.01 * rng.normal(size=3)
        gamma = pl.gamma.copy()
        if law == "normalized":
            gamma = gamma / (1.0 + T * float(np.trace(Y @ np.diag(gamma) @ Y.T)))
        G = np.diag(gamma)
        M = np.zeros((5, 5))
        M[:4, :4] = -G @ Y.T @ Y
        M[:4, 4] = G @ Y.T @ xdot
        want = (expm(M * dt) @ np.append(a0, 1.0))[:4]
        pl.update(Y, xdot, dt)
        if np.all((want > 0.05) & (want < 1.0)):  # projection inactive
            np.testing.assert_allclose(pl.a, want, rtol=1e-9, atol=1e-12)
            checked += 1
    assert checked >= 3


def test_rls_reset_rule_is_strict_and_the_forgetting_factor_is_exp():
    """|e| equal to RESET_MIN_N, or to ½|F|, is not a reset (the rule is strict); λ = e^{−dt/T}
    from the first step on, dt = 1 s included (exact binary values throughout)."""
    from forceqp.adaptation.rls import RESET_FRACTION

    fl = force_law("rls")
    fl.update(np.zeros(2), RESET_MIN_N, DT)  # prediction 0: e = F = RESET_MIN_N
    assert fl.resets == 0
    fl = force_law("rls")
    eta = np.array([2.0**-10, 0.0])  # prediction 4500/1024 exactly
    y = float(fl.W @ eta) / RESET_FRACTION  # e = ½F exactly, above RESET_MIN_N
    assert y - float(fl.W @ eta) == RESET_FRACTION * y > RESET_MIN_N
    fl.update(eta, y, DT)
    assert fl.resets == 0
    fl = force_law("rls", g=gains(memory=2.0))
    assert fl.forgetting(1.0) == math.exp(-0.5) and fl.forgetting(0.25) == math.exp(-0.125)
