"""Reference jump simulator: a straightforward plain-Python loop written from simulator.md.

It stores every sample in lists and applies the published bookkeeping afterwards by slicing, so it
shares no control flow with the numba kernel (which keeps running sums and two pending samples).
The arithmetic is written in the same order as the kernel so results agree to rounding.
"""

from __future__ import annotations

import math

THETA = 1.0472
PHI, RHO, SIGMA, K_SH, C_G, B, C, MU = 0.57, 1000.0, 1.2e5, 1600.0, 2.7, 17.2, 1.0, 2.0
TAN = math.tan(THETA)
COT = 1.0 / TAN
COS = math.cos(THETA)
M_B, M_F, GRAV, L, L1, L2 = 1.75, 0.175, 9.81, 0.27, 0.1, 0.2
R_M, K_T = 0.186, 0.09549296586
CAP = 2.0 * 3.5 / L1
K_C, D_C, D_E = 250.0, 0.5, 5.0


def ground(z, R):
    zc = min(z, R * TAN / MU)
    q = MU * zc / TAN
    R2 = R * R
    area = math.pi * (R2 + q * q - 2.0 * R * q)
    s_flat = (math.pi * R2 * zc
              + math.pi * MU * MU * zc * zc * zc * COT * COT / 3.0
              - math.pi * R * MU * zc * zc * COT)
    s_cone = math.pi * R2 / COS + s_flat / COS
    f_k = (K_SH / (math.pi * R2)) * s_flat + SIGMA * s_cone * z
    m_a = (PHI * RHO * MU * math.pi * zc
           * (R2 + (MU * zc) * (MU * zc) / (3.0 * TAN * TAN) - R * MU * zc / TAN)
           + C * z)
    dm_a = PHI * RHO * MU * area + C
    return f_k, m_a, B * C_G * dm_a


def jac(r):
    u = (L1 * L1 - L2 * L2 + r * r) / (2.0 * L1 * r)
    return (r * r - L1 * L1 + L2 * L2) / (2.0 * L1 * r * r * math.sqrt(1.0 - u * u))


def power(f, r, rate):
    tau = f / jac(r)
    c = tau / K_T
    return 2.0 * R_M * (c * 0.5) * (c * 0.5), tau * jac(r) * rate


def sgn(v):
    return 1.0 if v > 0 else (-1.0 if v < 0 else 0.0)


def regular(r):
    return 0.1 < r < 0.3


def simulate(R, k_e, d_ad=0.0, kgs=1.0, bgs=1.0, v0=-1.0, dt=1e-6, t_max=0.9, published=False):
    """Return a dict with status, joules, heat_j, mechanical_j, ground_spring_j, ground_dissipation_j,
    apex_m, max_depth_m, stance_s, n_samples."""
    state = (0.0, 0.0, v0, v0)
    k, d = K_C, D_C
    t_last = 0.0
    x_min = 0.0
    if published:
        gnd = (0.0, 0.0, bgs * ground(0.0, R)[2], M_F, True)  # (kg, fk, dg, foot mass, on)
    else:
        gnd = (0.0, 0.0, 0.0, M_F, False)
    # samples[i] = (state, k, d, ground spring work, ground dissipation of the step that produced it)
    samples = [(state, 0.0, 0.0, 0.0, 0.0)]
    paper_energy = []  # (heat W, mech W, r) per stance step, paper mode
    n_tick = max(1, int(0.001 / dt + 0.5))
    lift_step = None
    failed = None
    for n in range(int(t_max / dt)):
        xb, xf, vb, vf = state
        if published:
            tick = n * dt - t_last > 0.001
            if tick:
                t_last = n * dt
        else:
            tick = n % n_tick == 0
        if tick:
            if (vb - vf > 0 and xf < 0 and vb > 0) or L + xb - xf < 0.105:
                k, d = k_e, D_E + (d_ad * abs(vf) if vf < 0 else 0.0)
            else:
                k, d = K_C, D_C
        kg, fk, dg, m_fn, on = gnd
        f_unc = k * (xb - xf) + d * (vb - vf)
        if f_unc > m_fn * GRAV:
            lift_step = n
            break
        f = min(max(f_unc, -CAP), CAP)
        if on:
            f_g = kg * xf + sgn(vf) * dg * vf * vf
            gs, gd = fk * abs(vf) * dt, dg * abs(vf) * abs(vf) * abs(vf) * dt
        else:
            f_g, gs, gd = 0.0, 0.0, 0.0
        if not published:
            r = L + xb - xf
            if not regular(r):
                failed = "singular_leg"
                break
            paper_energy.append((power(-f, r, vb - vf), gs, gd, xf))
        a_b = -f / M_B - GRAV
        a_f = f / m_fn - f_g / m_fn - GRAV
        state = (xb + vb * dt, xf + vf * dt, vb + a_b * dt, vf + a_f * dt)
        samples.append((state, k, d, gs, gd))
        xf_new, vf_new = state[1], state[3]
        active = (published and n == 0) or (xf_new < x_min and vf_new < 0)
        x_min = min(x_min, xf_new)
        if active and xf_new != 0.0:
            z = abs(xf_new)
            f_k, m_a, d_g = ground(z, R)
            gnd = (kgs * f_k / z, kgs * f_k, bgs * d_g, M_F + m_a, True)
        else:
            gnd = (0.0, 0.0, 0.0, M_F, False)

    nan = float("nan")
    result = {"status": "ok", "joules": nan, "heat_j": nan, "mechanical_j": nan, "ground_spring_j": nan,
                  "ground_dissipation_j": nan, "apex_m": nan, "max_depth_m": nan, "stance_s": nan, "n_samples": 0}
    if failed is None and lift_step is None:
        failed = "no_liftoff"
        if published:
            result.update(status=failed, max_depth_m=min(s[0][1] for s in samples[:-2]))
            return result
    if failed is not None and not published:
        result.update(status=failed, max_depth_m=min(0.0, *[e[3] for e in paper_energy]),
                      n_samples=len(paper_energy))
        return result

    heat = mech = spring = diss = 0.0
    if published:
        kept = samples[: lift_step - 1] if lift_step is not None else samples
        for (xb, xf, vb, vf), ks, ds, gs, gd in kept:
            r = L + xb - xf
            if not regular(r):
                failed = "singular_leg"
                break
            h, w = power(-(ks * (xb - xf) + ds * (vb - vf)), r, vb - vf)
            heat += h * dt
            mech += w * dt
            spring += gs
            diss += gd
        depth = min(s[0][1] for s in kept)
        if failed is not None:
            result.update(status=failed, max_depth_m=depth)
            return result
        start = kept[-1][0]
        n_kept = len(kept)
        t_lo = (lift_step - 2) * dt
    else:
        for (h, w), gs, gd, _ in paper_energy:
            heat += h * dt
            mech += w * dt
            spring += gs
            diss += gd
        start = state
        depth = min(0.0, state[1], *[e[3] for e in paper_energy])
        n_kept = len(paper_energy)
        t_lo = lift_step * dt

    # Flight: ballistic, joined by the leg spring with the last gains, no cap, bare foot.
    flight = [start]
    for _ in range(int(t_max / dt)):
        xb, xf, vb, vf = flight[-1]
        f = k * (xb - xf) + d * (vb - vf)
        if not published:
            r = L + xb - xf
            if not regular(r):
                result.update(status="singular_leg", max_depth_m=depth)
                return result
            h, w = power(-f, r, vb - vf)
            heat += h * dt
            mech += w * dt
            n_kept += 1
        new = (xb + vb * dt, xf + vf * dt, vb + (-f / M_B - GRAV) * dt, vf + (f / M_F - GRAV) * dt)
        flight.append(new)
        if new[1] < 0 and new[2] < 0 and new[3] < 0:
            break
    else:
        result.update(status="no_touchdown", max_depth_m=depth)
        return result

    if published:
        after = flight[1:]
        apex = max(s[0] for s in after[:-1])
        for xb, xf, vb, vf in after[:-2]:
            r = L + xb - xf
            if not regular(r):
                result.update(status="singular_leg", max_depth_m=depth)
                return result
            h, w = power(-(K_C * (xb - xf) + d * (vb - vf)), r, vb - vf)
            heat += h * dt
            mech += w * dt
            n_kept += 1
    else:
        apex = max(s[0] for s in flight)
    result.update(joules=heat + mech, heat_j=heat, mechanical_j=mech, ground_spring_j=spring,
                  ground_dissipation_j=diss, apex_m=apex + L, max_depth_m=depth, stance_s=t_lo,
                  n_samples=n_kept)
    return result
