-- Simulator predictions: one row per simulated condition or sweep point of a run.
-- ad_coefficient_kg_per_s is NULL for the compression-extension controller (controller = 'CE').
-- Energies are NULL when status is not 'ok'. calibration_offset_j / calibrated_joules are filled
-- later (paper section 2.3.1: a constant per extension stiffness matching the measured CE mean).
CREATE TABLE predictions (
    run_id TEXT NOT NULL,
    point_index INTEGER NOT NULL,
    sweep_name TEXT NOT NULL,
    condition_id TEXT,
    mode TEXT NOT NULL CHECK (mode IN ('paper', 'published')),
    controller TEXT NOT NULL CHECK (controller IN ('CE', 'AD')),
    foot_radius_m DOUBLE NOT NULL,
    extension_stiffness_n_per_m DOUBLE NOT NULL,
    ad_coefficient_kg_per_s DOUBLE,
    kg_scale DOUBLE NOT NULL,
    bg_scale DOUBLE NOT NULL,
    v0_m_per_s DOUBLE NOT NULL,
    dt_s DOUBLE NOT NULL,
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
    calibration_offset_j DOUBLE,
    calibrated_joules DOUBLE,
    simulator_version TEXT NOT NULL,
    created_at TIMESTAMPTZ NOT NULL DEFAULT now(),
    PRIMARY KEY (run_id, point_index)
);
