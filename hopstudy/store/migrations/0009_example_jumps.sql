-- The example jumps the report draws (paper Figures 1 and 8), simulated and stored by `hopstudy
-- predict` under its prediction run, so the report reads them instead of running the simulator.
-- One row per example jump (the protocol's smallest foot and softest spring, CE and the middle AD
-- coefficient) with the jump's results; energies NULL when status is not 'ok'.
CREATE TABLE example_jumps (
    run_id TEXT NOT NULL,
    controller TEXT NOT NULL CHECK (controller IN ('CE', 'AD')),
    mode TEXT NOT NULL CHECK (mode IN ('paper', 'published')),
    foot_radius_m DOUBLE NOT NULL,
    extension_stiffness_n_per_m DOUBLE NOT NULL,
    ad_coefficient_kg_per_s DOUBLE NOT NULL,
    every_s DOUBLE NOT NULL,
    joules DOUBLE,
    heat_j DOUBLE,
    mechanical_j DOUBLE,
    ground_j DOUBLE,
    ground_spring_j DOUBLE,
    ground_dissipation_j DOUBLE,
    apex_m DOUBLE,
    max_depth_m DOUBLE,
    stance_s DOUBLE,
    n_samples BIGINT,
    status TEXT NOT NULL,
    simulator_version TEXT NOT NULL,
    created_at TIMESTAMPTZ NOT NULL DEFAULT now(),
    PRIMARY KEY (run_id, controller)
);

-- Their state every `every_s` seconds through stance and flight (columns as `hopstudy sweep --trajectory`).
CREATE TABLE example_jump_samples (
    run_id TEXT NOT NULL,
    controller TEXT NOT NULL,
    sample_index INTEGER NOT NULL,
    t_s DOUBLE NOT NULL,
    phase TEXT NOT NULL CHECK (phase IN ('stance', 'flight')),
    x_b_m DOUBLE,
    x_f_m DOUBLE,
    v_b_m_per_s DOUBLE,
    v_f_m_per_s DOUBLE,
    leg_force_n DOUBLE,
    ground_force_n DOUBLE,
    ground_power_w DOUBLE,
    controller_mode TEXT,
    k_n_per_m DOUBLE,
    d_kg_per_s DOUBLE,
    PRIMARY KEY (run_id, controller, sample_index)
);

-- The ground's power function (paper Eq. 2) over foot depth x foot velocity at the example foot,
-- over the depths and speeds the example stances reach.
CREATE TABLE ground_power_grid (
    run_id TEXT NOT NULL,
    foot_radius_m DOUBLE NOT NULL,
    depth_index INTEGER NOT NULL,
    velocity_index INTEGER NOT NULL,
    x_f_m DOUBLE NOT NULL,
    v_f_m_per_s DOUBLE NOT NULL,
    power_w DOUBLE NOT NULL,
    PRIMARY KEY (run_id, depth_index, velocity_index)
);
