"""Numba kernel of one vertical jump on granular media (simulator.md), batched over sweep points.

Everything here works on plain floats so that numba compiles few signatures (one per entry point);
`cache=True` keeps the compiled code between processes. The constants are module globals, frozen
into the compiled code, so they live in this file (editing it invalidates numba's cache) or in
layout.py, whose hash this file records. hopstudy.sim.compiled compiles these same functions ahead of
time for sweeps (jump_batch_serial with its own options), so a sweep need not start numba.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from hopstudy.sim.layout import (  # noqa: F401 (the interface, re-exported)
    DEFAULT_DT_S,
    DEFAULT_T_MAX_S,
    DEFAULT_V0_M_PER_S,
    IN_FIELDS,
    INVALID_POINT,
    N_OUT,
    N_REC,
    NO_LIFTOFF,
    NO_TOUCHDOWN,
    OK,
    OUT_FIELDS,
    REC_FIELDS,
    SINGULAR_LEG,
    TICK_S,
)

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
HEAT_PER_FORCE2 = R_MOTOR_OHM / (2.0 * K_T_NM_PER_A * K_T_NM_PER_A)
R_LEG_MIN_M = 0.1  # l2 - l1
R_LEG_MAX_M = 0.3  # l1 + l2 (written out: 0.1 + 0.2 rounds above 0.3)

# Controller.
K_COMPRESSION_N_PER_M = 250.0
D_COMPRESSION_KG_PER_S = 0.5
D_EXTENSION_KG_PER_S = 5.0
SHORT_LEG_M = 0.105
# The interface (rows, status codes, defaults, TICK_S) lives in layout.py, which a sweep reads without
# numba; its SHA-256 is recorded here so that an edit of it is an edit of this file (numba's cache).
LAYOUT_SHA256 = "7bad56f59b5abe78341e23eaaca6988e457e0376eaf870f92b514b14e9a79fde"

# Samples whose motor energy is summed in one vector pass.
ENERGY_BLOCK = 1024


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
def _ground_constants(radius_m):
    """What ground_terms of one foot shares at every depth past the critical one (the cone complete):
    (z_crit, the constant part of F_k, sigma * S_cone, the cone's added mass, d_g), computed with
    ground_terms' own arithmetic."""
    z_crit = radius_m * TAN_THETA / MU
    _, s_flat, s_cone, _, _, _, d_g = ground_terms(z_crit, radius_m)
    r2 = radius_m * radius_m
    cone_mass = (PHI * RHO_KG_PER_M3 * MU * math.pi * z_crit
                 * (r2 + (MU * z_crit) * (MU * z_crit) / (3.0 * TAN_THETA * TAN_THETA)
                    - radius_m * MU * z_crit / TAN_THETA))
    return z_crit, (K_SH / (math.pi * r2)) * s_flat, SIGMA * s_cone, cone_mass, d_g


@njit(cache=True)
def _ground_step(z, radius_m, gc):
    """(F_k, m_a, d_g) at depth z, equal to ground_terms(z, radius_m) bit for bit; past the critical
    depth from the foot's constants `gc` (_ground_constants). The foot's motion depends on these
    bits: at high AD coefficients one ulp changes the step the liftoff test trips at."""
    z_crit, flat_force, cone_stress, cone_mass, d_g = gc
    if z >= z_crit:
        return flat_force + cone_stress * z, cone_mass + C_SHED * z, d_g
    terms = ground_terms(z, radius_m)
    return terms[3], terms[4], terms[6]


@njit(cache=True, error_model="numpy")
def _motor_energy(f, r, leg_rate, dt):
    """motor_powers(f, r, leg_rate) times dt (heat J, mechanical J), in closed form: no square root
    and one division (where r is regular).

    The motors' mechanical power tau * J * rate is f * rate, and since
    1 - u^2 = (r_max - r)(r - r_min)(r + r_min)(r + r_max) / (2 l1 r)^2 with r_min = l2 - l1,
    r_max = l1 + l2, the heat 2 R_m (tau / (2 k_t))^2 is R_m / (2 k_t^2) * (f r / N)^2 * P with
    N = r^2 - l1^2 + l2^2 and P that product; it agrees with motor_powers to a few ulp, and better
    near the singular lengths, where 1 - u^2 cancels.
    """
    q = f * r / (r * r - L1_M * L1_M + L2_M * L2_M)
    p = (R_LEG_MAX_M - r) * (r - R_LEG_MIN_M) * (r + R_LEG_MIN_M) * (r + R_LEG_MAX_M)
    return HEAT_PER_FORCE2 * q * q * p * dt, f * leg_rate * dt


@njit(cache=True, error_model="numpy")
def _energy_flush(buf, n_kept, n_held, dt, heat, mech):
    """Add the motor energy (_motor_energy) of the first `n_kept` samples held in `buf` (rows: force,
    leg length, leg rate) to heat and mech in sample order and move the other `n_held - n_kept` to
    the front; returns (heat, mech, samples still held). The per-sample closed form runs as one
    loop over arrays (vectorised), apart from the step loop and its dependency chain."""
    f, r, rate, h, w = buf[0], buf[1], buf[2], buf[3], buf[4]
    for i in range(n_kept):
        h[i], w[i] = _motor_energy(f[i], r[i], rate[i], dt)
    # Four partial sums in turn: four addition chains in flight instead of one.
    heat_part = np.zeros(4)
    mech_part = np.zeros(4)
    n4 = n_kept - n_kept % 4
    for i in range(0, n4, 4):
        for j in range(4):
            heat_part[j] += h[i + j]
            mech_part[j] += w[i + j]
    for i in range(n4, n_kept):
        heat_part[0] += h[i]
        mech_part[0] += w[i]
    heat += (heat_part[0] + heat_part[1]) + (heat_part[2] + heat_part[3])
    mech += (mech_part[0] + mech_part[1]) + (mech_part[2] + mech_part[3])
    for i in range(n_held - n_kept):
        f[i], r[i], rate[i] = f[n_kept + i], r[n_kept + i], rate[n_kept + i]
    return heat, mech, n_held - n_kept


@njit(inline="always", error_model="numpy")
def _put(buf, i, f, r, leg_rate):
    """Hold sample i (force, leg length, leg rate) for _energy_flush."""
    buf[0, i] = f
    buf[1, i] = r
    buf[2, i] = leg_rate


@njit(inline="always", error_model="numpy")
def _jump(p, published, rec, stride, out):
    """The body of `jump`, inlined where `published` and `stride` are constants so that the
    compiler drops the other mode's bookkeeping. The state lives in local scalars and per-foot
    ground constants are computed once. The motion's arithmetic is that of the plain loop
    (tests/sim_oracle.py) operation for operation, so states, depth, apex and stance time are its
    very bits; only the motor energy (_motor_energy), which feeds nothing back, is summed from a
    closed form."""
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
    gc = _ground_constants(radius)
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
    # Samples whose motor energy is still to be added: n_held in ebuf, the first n_kept of them kept.
    ebuf = np.empty((5, ENERGY_BLOCK))
    n_held = 0
    n_kept = 0
    g_spring = 0.0
    g_diss = 0.0
    depth = 0.0
    n_samples = 0
    singular = False
    # Published bookkeeping keeps a sample only two samples later: pending slots a (older), b.
    a_gs = a_gd = a_xf = 0.0
    b_gs = b_gd = b_xf = 0.0
    a_bad = b_bad = False
    a_full = b_full = False
    # Sample j's state in row j % 4 (published flight restarts from sample n-2).
    recent = np.empty((4, 4))
    recent[0, 0], recent[0, 1], recent[0, 2], recent[0, 3] = xb, xf, vb, vf
    if published:
        b_full = True  # sample 0 carries gains 0 and adds nothing
        ebuf[0, 0] = 0.0
        ebuf[1, 0] = LEG_LENGTH_M
        ebuf[2, 0] = 0.0
        n_held = 1

    lifted = False
    to_tick = 0
    n = 0
    while n < max_steps:
        if published:
            if n * dt - t_last > TICK_S:
                t_last = n * dt
                tick = True
            else:
                tick = False
        else:
            tick = to_tick == 0
            to_tick = n_tick - 1 if tick else to_tick - 1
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
            speed = abs(vf)
            f_g = kg * xf + _sign(vf) * dg * vf * vf
            step_gs = fk * speed * dt
            step_gd = dg * speed * speed * speed * dt
        else:
            f_g = 0.0
            step_gs = 0.0
            step_gd = 0.0
        if stride > 0 and n % stride == 0:
            nrec = _record(rec, nrec, n * dt, 0.0, xb, xf, vb, vf, -f_bf, -f_g,
                           -(step_gs + step_gd) / dt, ext, k, d)
        if not published:
            r = LEG_LENGTH_M + xb - xf
            if not leg_ok(r):
                singular = True
                break
            if n_held == ENERGY_BLOCK:
                heat, mech, n_held = _energy_flush(ebuf, n_held, n_held, dt, heat, mech)
            _put(ebuf, n_held, -f_bf, r, vb - vf)
            n_held += 1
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
                n_kept += 1
                g_spring += a_gs
                g_diss += a_gd
                n_samples += 1
                depth = min(depth, a_xf)
            a_gs, a_gd, a_xf, a_bad, a_full = b_gs, b_gd, b_xf, b_bad, b_full
            rn = LEG_LENGTH_M + xb - xf
            b_bad = not leg_ok(rn)
            if n_held == ENERGY_BLOCK:
                heat, mech, n_held = _energy_flush(ebuf, n_kept, n_held, dt, heat, mech)
                n_kept = 0
            _put(ebuf, n_held, -(k * (xb - xf) + d * (vb - vf)), rn, vb - vf)
            n_held += 1
            b_gs = step_gs
            b_gd = step_gd
            b_xf = xf
            b_full = True
            row = (n + 1) & 3
            recent[row, 0], recent[row, 1], recent[row, 2], recent[row, 3] = xb, xf, vb, vf
        # Ground for the next step.
        if published and n == 0:
            active = True
        else:
            active = xf < x_min and vf < 0.0
        x_min = min(x_min, xf)
        if active and xf != 0.0:
            z = abs(xf)
            f_k, m_a, d_g = _ground_step(z, radius, gc)
            fk = kgs * f_k
            kg = fk / z
            dg = bgs * d_g
            m_fn = M_FOOT_KG + m_a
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
        row = n_lo & 3
        xb, xf, vb, vf = recent[row, 0], recent[row, 1], recent[row, 2], recent[row, 3]
        k_energy = K_COMPRESSION_N_PER_M
        n_held = n_kept  # the two pending samples are not kept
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
    # Flight is linear in the state: the gains and dt folded into per-mass constants keep the
    # divisions off the step-to-step dependency chain. Each velocity still takes its step's change
    # in one addition, as the plain loop does: over 1e5 steps that rounding is systematic, and a
    # second rounding per step would move the apex by about 1e-12 m.
    kb_dt = k_f * dt / M_BODY_KG
    db_dt = d_f * dt / M_BODY_KG
    kf_dt = k_f * dt / M_FOOT_KG
    df_dt = d_f * dt / M_FOOT_KG
    g_dt = G * dt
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
            if n_held == ENERGY_BLOCK:
                heat, mech, n_held = _energy_flush(ebuf, n_held, n_held, dt, heat, mech)
            _put(ebuf, n_held, -f_leg, r, vb - vf)
            n_held += 1
            n_samples += 1
        leg = xb - xf
        rate = vb - vf
        xb = xb + vb * dt
        xf = xf + vf * dt
        vb = vb + ((-g_dt - kb_dt * leg) - db_dt * rate)
        vf = vf + ((kf_dt * leg - g_dt) + df_dt * rate)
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
                n_kept += 1
                n_samples += 1
            if down:
                landed = True
                break
            c_xb = xb
            c_full = True
            a_bad, a_full = b_bad, b_full
            rn = LEG_LENGTH_M + xb - xf
            b_bad = not leg_ok(rn)
            if n_held == ENERGY_BLOCK:
                heat, mech, n_held = _energy_flush(ebuf, n_kept, n_held, dt, heat, mech)
                n_kept = 0
            _put(ebuf, n_held, -(k_energy * (xb - xf) + d_f * (vb - vf)), rn, vb - vf)
            n_held += 1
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
    if not published:
        n_kept = n_held
    heat, mech, n_held = _energy_flush(ebuf, n_kept, n_held, dt, heat, mech)
    out[0] = OK
    out[1] = heat + mech
    out[2] = heat
    out[3] = mech
    out[4] = g_spring
    out[5] = g_diss
    out[6] = apex + LEG_LENGTH_M
    return nrec


@njit(cache=True, error_model="numpy")
def jump(p, published, rec, stride, out):
    """Simulate one jump with inputs p (IN_FIELDS) into out (OUT_FIELDS); returns rows recorded.

    `published` switches on every bookkeeping quirk of the published code (simulator.md).
    Every `stride`-th step (stride > 0) the start-of-step state and forces go to `rec`.
    """
    if published:
        return _jump(p, True, rec, stride, out)
    return _jump(p, False, rec, stride, out)


@njit(cache=True, nogil=True, error_model="numpy")
def jump_batch_serial(params, published):
    """All rows of params (n x IN_FIELDS) on one thread, releasing the GIL (for Dask worker threads);
    returns n x OUT_FIELDS. Each mode's loop is compiled with the recording switched off."""
    n = params.shape[0]
    out = np.empty((n, N_OUT))
    rec = np.empty((0, N_REC))
    if published:
        for i in range(n):
            _jump(params[i], True, rec, 0, out[i])
    else:
        for i in range(n):
            _jump(params[i], False, rec, 0, out[i])
    return out


@njit(cache=True, parallel=True, error_model="numpy")
def jump_batch(params, published):
    """Same as jump_batch_serial over the cores."""
    n = params.shape[0]
    out = np.empty((n, N_OUT))
    for i in prange(n):
        out[i] = jump_batch_serial(params[i:i + 1], published)[0]
    return out
