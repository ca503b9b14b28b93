"""Numba kernel of one vertical jump on granular media (simulator.md), batched over sweep points.

Everything here works on plain floats so that numba compiles few signatures (one per entry point);
`cache=True` keeps the compiled code between processes. The constants are module globals, frozen
into the compiled code, so they live in this file (editing it invalidates numba's cache).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

# Ground (Aguilar and Goldman 2016, poppy seeds).
THETA_RAD = 1.0472
PHI = 0.57
RHO_KG_PER_M3 = 1000.0
SIGMA = 1.2e5
K_SH = 1600.0
C_G = 2.7
B_DRAG = 17.2
C_SHED = 1.0
MU = 2.0
TAN_THETA = math.tan(THETA_RAD)
COT_THETA = 1.0 / TAN_THETA
COS_THETA = math.cos(THETA_RAD)

# Robot.
M_BODY_KG = 1.75
M_FOOT_KG = 0.175
G = 9.81
LEG_LENGTH_M = 0.27
L1_M = 0.1
L2_M = 0.2
R_MOTOR_OHM = 0.186
K_T_NM_PER_A = 0.09549296586
STALL_TORQUE_NM = 3.5
FORCE_CAP_N = 2.0 * STALL_TORQUE_NM / L1_M
R_LEG_MIN_M = 0.1  # l2 - l1
R_LEG_MAX_M = 0.3  # l1 + l2 (written out: 0.1 + 0.2 rounds above 0.3)

# Controller.
K_COMPRESSION_N_PER_M = 250.0
D_COMPRESSION_KG_PER_S = 0.5
D_EXTENSION_KG_PER_S = 5.0
SHORT_LEG_M = 0.105
TICK_S = 0.001

DEFAULT_V0_M_PER_S = -1.0
DEFAULT_DT_S = 1e-6
DEFAULT_T_MAX_S = 0.9

# Status codes of a jump (see model.STATUS_NAMES).
OK = 0
SINGULAR_LEG = 1
NO_LIFTOFF = 2
NO_TOUCHDOWN = 3
INVALID_POINT = 4

# Layout of one input row and one output row of the batch kernels.
IN_FIELDS = ("foot_radius_m", "extension_stiffness_n_per_m", "ad_coefficient_kg_per_s",
             "kg_scale", "bg_scale", "v0_m_per_s", "dt_s", "t_max_s")
OUT_FIELDS = ("status", "joules", "heat_j", "mechanical_j", "ground_spring_j", "ground_dissipation_j",
              "apex_m", "max_depth_m", "stance_s", "n_samples", "flight_start_s")
N_OUT = len(OUT_FIELDS)

# Columns of a recorded trajectory row.
REC_FIELDS = ("t_s", "flight", "x_b_m", "x_f_m", "v_b_m_per_s", "v_f_m_per_s", "leg_force_n",
              "ground_force_n", "ground_power_w", "extension", "k_n_per_m", "d_kg_per_s")
N_REC = len(REC_FIELDS)


@njit(cache=True)
def ground_terms(z, radius_m):
    """Added-mass ground at intrusion depth z >= 0: (A, S_flat, S_cone, F_k, m_a, dm_a/dz, d_g)."""
    z_crit = radius_m * TAN_THETA / MU
    zc = min(z_crit, z)
    r2 = radius_m * radius_m
    q = MU * zc / TAN_THETA
    area = math.pi * (r2 + q * q - 2.0 * radius_m * q)
    s_flat = (math.pi * r2 * zc
              + math.pi * MU * MU * zc * zc * zc * COT_THETA * COT_THETA / 3.0
              - math.pi * radius_m * MU * zc * zc * COT_THETA)
    s_cone = math.pi * r2 / COS_THETA + s_flat / COS_THETA
    f_k = (K_SH / (math.pi * r2)) * s_flat + SIGMA * s_cone * z
    m_a = (PHI * RHO_KG_PER_M3 * MU * math.pi * zc
           * (r2 + (MU * zc) * (MU * zc) / (3.0 * TAN_THETA * TAN_THETA) - radius_m * MU * zc / TAN_THETA)
           + C_SHED * z)
    dm_a = PHI * RHO_KG_PER_M3 * MU * area + C_SHED
    d_g = B_DRAG * C_G * dm_a
    return area, s_flat, s_cone, f_k, m_a, dm_a, d_g


@njit(cache=True)
def motor_angle(r):
    """Motor angle theta_m(r) of the symmetric five-bar leg (rad)."""
    return math.pi - math.acos((L1_M * L1_M - L2_M * L2_M + r * r) / (2.0 * L1_M * r))


@njit(cache=True)
def leg_jacobian(r):
    """J(r) = d theta_m / d r; singular at r = l2 - l1 and r = l1 + l2."""
    u = (L1_M * L1_M - L2_M * L2_M + r * r) / (2.0 * L1_M * r)
    return (r * r - L1_M * L1_M + L2_M * L2_M) / (2.0 * L1_M * r * r * math.sqrt(1.0 - u * u))


@njit(cache=True)
def leg_ok(r):
    """True where the kinematics are regular (l2 - l1 < r < l1 + l2)."""
    return r > R_LEG_MIN_M and r < R_LEG_MAX_M


@njit(cache=True)
def motor_powers(f, r, leg_rate):
    """(heat W, mechanical W) of the two motors exerting leg force f at leg length r."""
    tau = f / leg_jacobian(r)
    c = tau / K_T_NM_PER_A
    heat = 2.0 * R_MOTOR_OHM * (c * 0.5) * (c * 0.5)
    mech = tau * leg_jacobian(r) * leg_rate
    return heat, mech


@njit(cache=True)
def _sign(v):
    if v > 0.0:
        return 1.0
    if v < 0.0:
        return -1.0
    return 0.0


@njit(cache=True)
def _record(rec, i, t, flight, xb, xf, vb, vf, leg_f, ground_f, ground_p, ext, k, d):
    if i < rec.shape[0]:
        rec[i, 0] = t
        rec[i, 1] = flight
        rec[i, 2] = xb
        rec[i, 3] = xf
        rec[i, 4] = vb
        rec[i, 5] = vf
        rec[i, 6] = leg_f
        rec[i, 7] = ground_f
        rec[i, 8] = ground_p
        rec[i, 9] = ext
        rec[i, 10] = k
        rec[i, 11] = d
    return i + 1


@njit(cache=True)
def jump(p, published, rec, stride, out):
    """Simulate one jump with inputs p (IN_FIELDS) into out (OUT_FIELDS); returns rows recorded.

    `published` switches on every bookkeeping quirk of the published code (simulator.md).
    Every `stride`-th step (stride > 0) the start-of-step state and forces go to `rec`.
    """
    radius, k_e, d_ad, kgs, bgs, v0, dt, t_max = p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7]
    for j in range(N_OUT):
        out[j] = math.nan
    out[9] = 0.0
    if not (radius > 0.0 and k_e > 0.0 and d_ad >= 0.0 and kgs >= 0.0 and bgs >= 0.0
            and dt > 0.0 and dt <= TICK_S and t_max > 0.0 and math.isfinite(v0)):
        out[0] = INVALID_POINT
        return 0
    n_tick = max(1, int(TICK_S / dt + 0.5))
    max_steps = int(t_max / dt)
    nrec = 0

    xb = 0.0
    xf = 0.0
    vb = v0
    vf = v0
    k = K_COMPRESSION_N_PER_M
    d = D_COMPRESSION_KG_PER_S
    ext = 0.0
    t_last = 0.0
    x_min = 0.0
    # Ground coefficients for the coming step.
    kg = 0.0
    dg = 0.0
    fk = 0.0
    m_fn = M_FOOT_KG
    on = False
    if published:
        dg = bgs * ground_terms(0.0, radius)[6]
        on = True

    heat = 0.0
    mech = 0.0
    g_spring = 0.0
    g_diss = 0.0
    depth = 0.0
    n_samples = 0
    singular = False
    # Published bookkeeping keeps a sample only two samples later: pending slots a (older), b.
    a_heat = a_mech = a_gs = a_gd = a_xf = 0.0
    b_heat = b_mech = b_gs = b_gd = b_xf = 0.0
    a_bad = b_bad = False
    a_full = b_full = False
    # States of the last three samples (published flight restarts from sample n-2).
    s1 = np.zeros(4)
    s2 = np.zeros(4)
    s3 = np.zeros(4)
    s1[0] = xb
    s1[1] = xf
    s1[2] = vb
    s1[3] = vf
    if published:
        b_full = True  # sample 0 carries gains 0 and adds nothing

    lifted = False
    n = 0
    while n < max_steps:
        if published:
            if n * dt - t_last > TICK_S:
                t_last = n * dt
                tick = True
            else:
                tick = False
        else:
            tick = n % n_tick == 0
        if tick:
            rate = vb - vf
            if (rate > 0.0 and xf < 0.0 and vb > 0.0) or LEG_LENGTH_M + xb - xf < SHORT_LEG_M:
                k = k_e
                d = D_EXTENSION_KG_PER_S
                if vf < 0.0:
                    d += d_ad * abs(vf)
                ext = 1.0
            else:
                k = K_COMPRESSION_N_PER_M
                d = D_COMPRESSION_KG_PER_S
                ext = 0.0
        f_unc = k * (xb - xf) + d * (vb - vf)
        if f_unc > m_fn * G:
            lifted = True
            break
        f_bf = f_unc
        if f_bf > FORCE_CAP_N:
            f_bf = FORCE_CAP_N
        elif f_bf < -FORCE_CAP_N:
            f_bf = -FORCE_CAP_N
        if on:
            f_g = kg * xf + _sign(vf) * dg * vf * vf
            step_gs = fk * abs(vf) * dt
            step_gd = dg * abs(vf) * abs(vf) * abs(vf) * dt
        else:
            f_g = 0.0
            step_gs = 0.0
            step_gd = 0.0
        r = LEG_LENGTH_M + xb - xf
        if stride > 0 and n % stride == 0:
            nrec = _record(rec, nrec, n * dt, 0.0, xb, xf, vb, vf, -f_bf, -f_g,
                           -(step_gs + step_gd) / dt, ext, k, d)
        if not published:
            if not leg_ok(r):
                singular = True
                break
            h, w = motor_powers(-f_bf, r, vb - vf)
            heat += h * dt
            mech += w * dt
            g_spring += step_gs
            g_diss += step_gd
            n_samples += 1
            depth = min(depth, xf)
        a_b = -f_bf / M_BODY_KG - G
        a_f = f_bf / m_fn - f_g / m_fn - G
        xb = xb + vb * dt
        xf = xf + vf * dt
        vb = vb + a_b * dt
        vf = vf + a_f * dt
        if published:
            # Commit the older pending sample; the new sample (state after step n, gains of step n)
            # becomes pending.
            if a_full:
                if a_bad:
                    singular = True
                    break
                heat += a_heat
                mech += a_mech
                g_spring += a_gs
                g_diss += a_gd
                n_samples += 1
                depth = min(depth, a_xf)
            a_heat, a_mech, a_gs, a_gd, a_xf, a_bad, a_full = b_heat, b_mech, b_gs, b_gd, b_xf, b_bad, b_full
            rn = LEG_LENGTH_M + xb - xf
            b_bad = not leg_ok(rn)
            if b_bad:
                b_heat = b_mech = 0.0
            else:
                b_heat, b_mech = motor_powers(-(k * (xb - xf) + d * (vb - vf)), rn, vb - vf)
                b_heat *= dt
                b_mech *= dt
            b_gs = step_gs
            b_gd = step_gd
            b_xf = xf
            b_full = True
            for j in range(4):
                s3[j] = s2[j]
                s2[j] = s1[j]
            s1[0] = xb
            s1[1] = xf
            s1[2] = vb
            s1[3] = vf
        # Ground for the next step.
        if published and n == 0:
            active = True
        else:
            active = xf < x_min and vf < 0.0
        x_min = min(x_min, xf)
        if active and xf != 0.0:
            z = abs(xf)
            terms = ground_terms(z, radius)
            fk = kgs * terms[3]
            kg = fk / z
            dg = bgs * terms[6]
            m_fn = M_FOOT_KG + terms[4]
            on = True
        else:
            kg = 0.0
            dg = 0.0
            fk = 0.0
            m_fn = M_FOOT_KG
            on = False
        n += 1

    if singular:
        out[0] = SINGULAR_LEG
        out[7] = depth
        out[9] = n_samples
        return nrec
    if not lifted:
        out[0] = NO_LIFTOFF
        out[7] = depth
        out[9] = n_samples
        return nrec

    k_f = k
    d_f = d
    if published:
        # Liftoff found at step n: stance keeps samples 0..n-2, flight restarts from sample n-2.
        n_lo = max(n - 2, 0)
        src = s3 if n >= 2 else (s2 if n == 1 else s1)
        xb, xf, vb, vf = src[0], src[1], src[2], src[3]
        k_energy = K_COMPRESSION_N_PER_M
    else:
        n_lo = n
        k_energy = k_f
        depth = min(depth, xf)
    t_lo = n_lo * dt
    stance_s = t_lo

    apex = -math.inf if published else xb
    a_full = False
    b_full = False
    c_full = False
    c_xb = 0.0
    max_flight = int(t_max / dt)
    m = 0
    landed = False
    while m < max_flight:
        f_leg = k_f * (xb - xf) + d_f * (vb - vf)
        if stride > 0 and (n_lo + m) % stride == 0:
            nrec = _record(rec, nrec, t_lo + m * dt, 1.0, xb, xf, vb, vf, -f_leg, 0.0, 0.0, ext, k_f, d_f)
        if not published:
            r = LEG_LENGTH_M + xb - xf
            if not leg_ok(r):
                singular = True
                break
            h, w = motor_powers(-f_leg, r, vb - vf)
            heat += h * dt
            mech += w * dt
            n_samples += 1
        a_b = -f_leg / M_BODY_KG - G
        a_f = f_leg / M_FOOT_KG - G
        xb = xb + vb * dt
        xf = xf + vf * dt
        vb = vb + a_b * dt
        vf = vf + a_f * dt
        m += 1
        down = xf < 0.0 and vb < 0.0 and vf < 0.0
        if published:
            # Apex over all flight samples but the last; energy over all but the last two.
            if c_full and c_xb > apex:
                apex = c_xb
            if a_full:
                if a_bad:
                    singular = True
                    break
                heat += a_heat
                mech += a_mech
                n_samples += 1
            if down:
                landed = True
                break
            c_xb = xb
            c_full = True
            a_heat, a_mech, a_bad, a_full = b_heat, b_mech, b_bad, b_full
            rn = LEG_LENGTH_M + xb - xf
            b_bad = not leg_ok(rn)
            if b_bad:
                b_heat = b_mech = 0.0
            else:
                b_heat, b_mech = motor_powers(-(k_energy * (xb - xf) + d_f * (vb - vf)), rn, vb - vf)
                b_heat *= dt
                b_mech *= dt
            b_full = True
        else:
            apex = max(apex, xb)
            if down:
                landed = True
                break

    out[7] = depth
    out[8] = stance_s
    out[9] = n_samples
    out[10] = t_lo
    if singular:
        out[0] = SINGULAR_LEG
        return nrec
    if not landed:
        out[0] = NO_TOUCHDOWN
        return nrec
    out[0] = OK
    out[1] = heat + mech
    out[2] = heat
    out[3] = mech
    out[4] = g_spring
    out[5] = g_diss
    out[6] = apex + LEG_LENGTH_M
    return nrec


@njit(cache=True, parallel=True)
def jump_batch(params, published):
    """All rows of params (n x IN_FIELDS) over the cores; returns n x OUT_FIELDS."""
    n = params.shape[0]
    out = np.empty((n, N_OUT))
    for i in prange(n):
        rec = np.empty((0, N_REC))
        jump(params[i], published, rec, 0, out[i])
    return out


@njit(cache=True, nogil=True)
def jump_batch_serial(params, published):
    """Same as jump_batch on one thread, releasing the GIL (for Dask worker threads)."""
    n = params.shape[0]
    out = np.empty((n, N_OUT))
    rec = np.empty((0, N_REC))
    for i in range(n):
        jump(params[i], published, rec, 0, out[i])
    return out
