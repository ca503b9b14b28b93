-- Detected jumps (one row per jump of a pot-log version) and the reviewers' decisions.
-- Detections of a superseded pot log are marked stale, never deleted; decisions are only ever
-- appended, so the history of every jump stays.
CREATE TABLE jump_detections (
    jump_id TEXT NOT NULL,
    experiment_id TEXT NOT NULL,
    jump_index INTEGER NOT NULL,
    source_sha256 TEXT NOT NULL,
    signal_sha256 TEXT NOT NULL,
    segment INTEGER NOT NULL,
    first_line_no BIGINT,
    last_line_no BIGINT,
    n_window_samples INTEGER NOT NULL,
    t_release_s DOUBLE,
    t_touchdown_s DOUBLE,
    t_bottom_s DOUBLE,
    t_liftoff_s DOUBLE,
    t_apex_s DOUBLE,
    t_catch_s DOUBLE,
    release_m DOUBLE,
    touchdown_m DOUBLE,
    bottom_m DOUBLE,
    liftoff_m DOUBLE,
    apex_m DOUBLE,
    flight_s DOUBLE,
    stance_s DOUBLE,
    touchdown_speed_m_per_s DOUBLE,
    rise_m DOUBLE,
    ballistic_rise_m DOUBLE,
    apex_fit_rms_m DOUBLE,
    auto_flags TEXT NOT NULL,
    expected_jumps INTEGER,
    note TEXT,
    stale BOOLEAN NOT NULL DEFAULT FALSE,
    detected_at TIMESTAMPTZ NOT NULL DEFAULT now(),
    PRIMARY KEY (source_sha256, jump_index)
);

CREATE SEQUENCE review_decision_ids START 1;

CREATE TABLE review_decisions (
    decision_id BIGINT PRIMARY KEY DEFAULT nextval('review_decision_ids'),
    jump_id TEXT NOT NULL,
    signal_sha256 TEXT NOT NULL,
    decision TEXT NOT NULL CHECK (decision IN ('accepted', 'rejected')),
    reason TEXT,
    decided_by TEXT NOT NULL,
    decided_at TIMESTAMPTZ NOT NULL DEFAULT now(),
    method TEXT NOT NULL
);

-- Contract view: one row per current detected jump. The decision in force is the latest one made
-- on the signal the jump has now (same signal_sha256); without one the jump is pending.
CREATE VIEW jumps AS
WITH latest AS (
    SELECT *, row_number() OVER (
        PARTITION BY jump_id, signal_sha256 ORDER BY decided_at DESC, decision_id DESC) AS rank
    FROM review_decisions
)
SELECT d.jump_id, d.experiment_id, d.jump_index, d.t_release_s, d.t_touchdown_s, d.t_liftoff_s, d.t_apex_s,
       d.apex_m, d.flight_s, d.auto_flags,
       coalesce(l.decision, 'pending') AS decision, l.decided_by, l.decided_at, l.reason,
       l.method AS decision_method, d.t_bottom_s, d.t_catch_s, d.stance_s, d.touchdown_speed_m_per_s,
       d.release_m, d.liftoff_m, d.bottom_m, d.rise_m, d.ballistic_rise_m, d.note, d.segment,
       d.source_sha256, d.signal_sha256, d.first_line_no, d.last_line_no
FROM jump_detections d
LEFT JOIN latest l ON l.jump_id = d.jump_id AND l.signal_sha256 = d.signal_sha256 AND l.rank = 1
WHERE NOT d.stale;
