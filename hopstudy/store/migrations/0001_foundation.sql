-- Protocol versions, their conditions, plans and planned slots.
CREATE TABLE protocols (
    protocol_id TEXT PRIMARY KEY,
    name TEXT NOT NULL,
    sha256 TEXT NOT NULL,
    title TEXT,
    source_path TEXT,
    content_json TEXT NOT NULL,
    stored_at TIMESTAMPTZ DEFAULT now()
);

CREATE TABLE conditions (
    protocol_id TEXT NOT NULL REFERENCES protocols (protocol_id),
    condition_id TEXT PRIMARY KEY,
    code TEXT NOT NULL,
    foot_radius_m DOUBLE NOT NULL,
    extension_gain DOUBLE NOT NULL,
    extension_stiffness_n_per_m DOUBLE NOT NULL,
    controller TEXT NOT NULL CHECK (controller IN ('CE', 'AD')),
    ad_gain DOUBLE,
    ad_coefficient_kg_per_s DOUBLE,
    study_order INTEGER NOT NULL
);

CREATE TABLE plans (
    plan_id TEXT PRIMARY KEY,
    protocol_id TEXT NOT NULL REFERENCES protocols (protocol_id),
    days INTEGER NOT NULL,
    per_day INTEGER NOT NULL,
    order_choice TEXT NOT NULL,
    seed BIGINT NOT NULL,
    min_per_condition INTEGER NOT NULL,
    plan_sha256 TEXT NOT NULL,
    created_at TIMESTAMPTZ DEFAULT now()
);

CREATE TABLE plan_slots (
    plan_id TEXT NOT NULL REFERENCES plans (plan_id),
    experiment_id TEXT NOT NULL,
    day INTEGER NOT NULL,
    slot INTEGER NOT NULL,
    condition_id TEXT NOT NULL REFERENCES conditions (condition_id),
    seed BIGINT NOT NULL,
    day_order TEXT NOT NULL,
    block INTEGER,
    PRIMARY KEY (plan_id, experiment_id)
);
