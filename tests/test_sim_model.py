"""The jump simulator: ground and leg functions by hand, kernel against the plain-Python loop,
the published code's reference figures, and failure statuses."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import sim_oracle
from scipy.integrate import quad

from hopstudy.errors import HopstudyError
from hopstudy.sim import kernel
from hopstudy.sim.model import JumpResult, SimPoint, simulate_jump, trajectory

FIELDS = ("joules", "heat_j", "mechanical_j", "ground_spring_j", "ground_dissipation_j", "apex_m",
          "max_depth_m", "stance_s", "n_samples")


def hand_ground(z: float, R: float):
    """Aguilar-Goldman terms written out independently (cone radius shrinks linearly to 0 at z_c)."""
    th, phi, rho, sigma, k_sh, c_g, b, C, mu = 1.0472, 0.57, 1000.0, 1.2e5, 1600.0, 2.7, 17.2, 1.0, 2.0
    z_c = R * math.tan(th) / mu
    h = min(z, z_c)
    radius_at = R - mu * h / math.tan(th)  # flat radius left at the clamped depth
    area = math.pi * radius_at**2
    s_flat = math.pi * (R**2 * h + (mu / math.tan(th)) ** 2 * h**3 / 3 - R * (mu / math.tan(th)) * h**2)
    s_cone = (math.pi * R**2 + s_flat) / math.cos(th)
    f_k = k_sh * s_flat / (math.pi * R**2) + sigma * s_cone * z
    m_a = phi * rho * mu * math.pi * h * (R**2 + (mu * h) ** 2 / (3 * math.tan(th) ** 2) - R * mu * h / math.tan(th))
    m_a += C * z
    dm = phi * rho * mu * area + C
    return area, s_flat, s_cone, f_k, m_a, dm, b * c_g * dm


@pytest.mark.parametrize("R", [0.038, 0.051])
@pytest.mark.parametrize("fraction", [0.0, 0.1, 0.5, 0.99, 1.0, 1.7])
def test_ground_terms_match_hand_formulas(R, fraction):
    z_c = R * math.tan(1.0472) / 2.0
    z = fraction * z_c
    got = kernel.ground_terms(z, R)
    want = hand_ground(z, R)
    assert got == pytest.approx(want, rel=1e-12, abs=1e-15)


def test_ground_cone_is_complete_at_critical_depth():
    R = 0.038
    z_c = R * math.tan(1.0472) / 2.0
    area, _, _, _, m_a, dm, d_g = kernel.ground_terms(2 * z_c, R)
    assert area == pytest.approx(0.0, abs=1e-12)
    assert dm == pytest.approx(1.0)  # only shedding remains
    assert d_g == pytest.approx(17.2 * 2.7 * 1.0)
    # Past z_c only the shedding term C*z grows the added mass.
    assert m_a - kernel.ground_terms(z_c, R)[4] == pytest.approx(1.0 * z_c, rel=1e-9)
    # At the surface: the whole foot area, and a damping coefficient already acting.
    area0, s_flat0, _, f_k0, m_a0, _, d_g0 = kernel.ground_terms(0.0, R)
    assert area0 == pytest.approx(math.pi * R**2)
    assert (s_flat0, f_k0, m_a0) == (0.0, 0.0, 0.0)
    assert d_g0 == pytest.approx(17.2 * 2.7 * (0.57 * 1000 * 2 * math.pi * R**2 + 1))


@pytest.mark.parametrize("r", [0.11, 0.15, 0.2, 0.27, 0.29])
def test_leg_jacobian_is_derivative_of_motor_angle(r):
    h = 1e-7
    numeric = (kernel.motor_angle(r + h) - kernel.motor_angle(r - h)) / (2 * h)
    assert kernel.leg_jacobian(r) == pytest.approx(numeric, rel=1e-6)


def test_leg_singularities():
    assert kernel.leg_ok(0.2) and kernel.leg_ok(0.1001) and kernel.leg_ok(0.2999)
    assert not kernel.leg_ok(0.1) and not kernel.leg_ok(0.3) and not kernel.leg_ok(0.05)


def test_energy_of_known_force_history():
    """Constant 30 N while the leg extends 0.15 -> 0.25 m at 1 m/s: the mechanical work is F * dr
    and the heat is the integral of 2 R_m (tau / (2 k_t))^2 with tau = F / J(r)."""
    f, rate, dt = 30.0, 1.0, 1e-6
    heat = mech = 0.0
    for i in range(100_000):
        r = 0.15 + (i + 0.5) * rate * dt
        h, w = kernel.motor_powers(f, r, rate)
        heat += h * dt
        mech += w * dt
    assert mech == pytest.approx(f * 0.1, rel=1e-10)

    def jac(r):
        u = (0.01 - 0.04 + r * r) / (0.2 * r)
        return (r * r - 0.01 + 0.04) / (0.2 * r * r * math.sqrt(1 - u * u))

    want, _ = quad(lambda r: 2 * 0.186 * (f / jac(r) / 0.09549296586 / 2) ** 2 / rate, 0.15, 0.25)
    assert heat == pytest.approx(want, rel=1e-8)



def test_kernel_motor_energy_is_motor_powers_in_closed_form():
    """The kernel's closed form (one division, no square root) against motor_powers times dt, and
    against the exact rational value where 1 - u^2 cancels near the singular lengths."""
    from fractions import Fraction

    rng = np.random.default_rng(7)
    for r, f, rate in zip(rng.uniform(0.105, 0.295, 2000), rng.uniform(-70, 70, 2000), rng.uniform(-3, 3, 2000),
                          strict=True):
        h, w = kernel.motor_powers(f, r, rate)
        h_dt, w_dt = kernel._motor_energy(f, r, rate, 1e-6)
        assert h_dt == pytest.approx(h * 1e-6, rel=1e-13)
        assert w_dt == pytest.approx(w * 1e-6, rel=1e-13)
    for r in (0.1 + 1e-9, 0.3 - 1e-9):
        fr, l1, l2 = Fraction(r), Fraction(1, 10), Fraction(2, 10)
        one_minus_u2 = 1 - ((l1 * l1 - l2 * l2 + fr * fr) / (2 * l1 * fr)) ** 2
        inv_j2 = (2 * l1 * fr * fr) ** 2 * one_minus_u2 / (fr * fr - l1 * l1 + l2 * l2) ** 2
        exact = 2 * Fraction(0.186) * (Fraction(30.0) / Fraction(0.09549296586) / 2) ** 2 * inv_j2
        assert kernel._motor_energy(30.0, r, 1.0, 1.0)[0] == pytest.approx(float(exact), rel=1e-12)


@pytest.mark.parametrize("R", [0.02, 0.038, 0.051])
def test_kernel_ground_step_is_ground_terms_bit_for_bit(R):
    """The kernel's per-step ground (critical-depth parts precomputed) must give ground_terms' very
    bits: the jump's motion is chaotic enough at high AD that one ulp moves the liftoff step."""
    gc = kernel._ground_constants(R)
    z_crit = gc[0]
    for z in [*np.linspace(1e-9, 3 * z_crit, 2001), z_crit, np.nextafter(z_crit, 0.0), np.nextafter(z_crit, 1.0)]:
        terms = kernel.ground_terms(float(z), R)
        assert kernel._ground_step(float(z), R, gc) == (terms[3], terms[4], terms[6])

ORACLE_POINTS = [
    (0.038, 835.36, 0.0, 1.0, 1.0),
    (0.051, 1091.36, 517.67, 1.0, 1.0),
    (0.038, 1091.36, 849.67, 0.5, 2.0),
    (0.051, 835.36, 185.67, 2.0, 0.5),
]


@pytest.mark.parametrize("published", [False, True])
@pytest.mark.parametrize("point", ORACLE_POINTS)
def test_kernel_equals_plain_python_loop(point, published):
    R, k_e, d_ad, kgs, bgs = point
    want = sim_oracle.simulate(R, k_e, d_ad, kgs, bgs, -1.0, 1e-5, 0.9, published=published)
    got = simulate_jump(SimPoint(R, k_e, d_ad, kgs, bgs, dt_s=1e-5), "published" if published else "paper")
    assert got.status == want["status"] == "ok"
    for name in FIELDS:
        assert getattr(got, name) == pytest.approx(want[name], rel=1e-12), name


def test_kernel_equals_plain_python_loop_at_paper_time_step():
    want = sim_oracle.simulate(0.038, 1091.36, 517.67, published=False)
    got = simulate_jump(SimPoint(0.038, 1091.36, 517.67))
    for name in FIELDS:
        assert getattr(got, name) == pytest.approx(want[name], rel=1e-12), name


def test_published_mode_reproduces_reference_figures():
    ce = simulate_jump(SimPoint(0.038, 835.36), "published")
    assert ce.status == "ok"
    assert ce.joules == pytest.approx(44.4, abs=0.05)
    assert ce.apex_m == pytest.approx(0.387, abs=0.0005)
    assert ce.max_depth_m == pytest.approx(-0.052, abs=0.0005)
    ad = simulate_jump(SimPoint(0.038, 835.36, 517.67), "published")
    assert ad.joules == pytest.approx(27.1, abs=0.05)
    assert ad.apex_m == pytest.approx(0.383, abs=0.0005)
    assert ce.ground_j == pytest.approx(ce.ground_spring_j + ce.ground_dissipation_j)
    assert ad.ground_j < ce.ground_j  # AD gives less energy to the ground (paper section 2.2.2)


def test_paper_mode_ad_below_ce_on_paper_conditions():
    for R in (0.038, 0.051):
        for k_e in (835.36, 1091.36):
            ce = simulate_jump(SimPoint(R, k_e))
            assert ce.status == "ok"
            for gain in (50, 100, 150, 200, 250):
                ad = simulate_jump(SimPoint(R, k_e, 3.32 * gain + 19.67))
                assert ad.status == "ok"
                assert ad.joules < ce.joules, (R, k_e, gain)


def test_paper_mode_books_the_applied_force():
    """The published mode books the uncapped force, which costs more than the force actually applied."""
    paper = simulate_jump(SimPoint(0.038, 835.36))
    published = simulate_jump(SimPoint(0.038, 835.36), "published")
    assert paper.joules < published.joules - 5
    assert paper.apex_m == pytest.approx(published.apex_m, abs=1e-4)


@pytest.mark.parametrize("mode", ["paper", "published"])
def test_fast_touchdown_is_a_singular_leg_not_a_nan(mode):
    got = simulate_jump(SimPoint(0.038, 835.36, v0_m_per_s=-1.5, dt_s=1e-5), mode)
    assert got.status == "singular_leg"
    assert math.isnan(got.joules) and not got.ok
    want = sim_oracle.simulate(0.038, 835.36, v0=-1.5, dt=1e-5, published=mode == "published")
    assert want["status"] == "singular_leg"


@pytest.mark.parametrize("mode", ["paper", "published"])
def test_run_that_never_lifts_off_is_reported(mode):
    got = simulate_jump(SimPoint(0.038, 835.36, dt_s=1e-5, t_max_s=0.05), mode)
    assert got.status == "no_liftoff"
    assert math.isnan(got.joules) and got.max_depth_m < 0


def test_invalid_point_and_mode():
    assert simulate_jump(SimPoint(-0.038, 835.36)).status == "invalid_point"
    assert simulate_jump(SimPoint(0.038, 835.36, dt_s=0.01)).status == "invalid_point"
    with pytest.raises(HopstudyError, match="mode"):
        simulate_jump(SimPoint(0.038, 835.36), "fast")


def test_jump_result_is_frozen():
    got = simulate_jump(SimPoint(0.038, 835.36, dt_s=1e-5))
    assert isinstance(got, JumpResult)
    with pytest.raises(dataclasses.FrozenInstanceError):
        got.joules = 0.0  # type: ignore[misc]


def test_trajectory_for_figures_1_and_8():
    ce = trajectory({"foot_radius_m": 0.038, "extension_stiffness_n_per_m": 835.36, "ad_coefficient_kg_per_s": 0})
    ad = trajectory(SimPoint(0.038, 835.36, 517.67))
    for df in (ce, ad):
        assert list(df.columns[:10]) == ["t_s", "phase", "x_b_m", "x_f_m", "v_b_m_per_s", "v_f_m_per_s",
                                         "leg_force_n", "ground_force_n", "ground_power_w", "controller_mode"]
        assert np.all(np.diff(df["t_s"]) > 0)
        assert np.diff(df["t_s"]).max() == pytest.approx(1e-4)
        stance = df[df["phase"] == "stance"]
        flight = df[df["phase"] == "flight"]
        assert len(stance) > 100 and len(flight) > 100 and stance["t_s"].max() < flight["t_s"].min()
        assert set(stance["controller_mode"]) == {"compression", "extension"}
        assert (stance["leg_force_n"].abs() <= 70 + 1e-9).all()
        assert (df["ground_power_w"] <= 0).all() and (flight["ground_force_n"] == 0).all()
        assert df.attrs["jump"]["status"] == "ok"
    # The CE foot is pushed deeper at the switch to extension than the AD foot (paper Figure 8).
    assert ce["x_f_m"].min() < ad["x_f_m"].min() - 0.005
    assert ce.attrs["jump"]["max_depth_m"] == pytest.approx(ce["x_f_m"].min(), abs=1e-4)
