-- A reviewer can take a decision back: a `reset` row puts the jump back to pending while every
-- earlier decision stays in the history. DuckDB cannot alter a CHECK constraint, so the decisions
-- table is rebuilt with the same columns, ids and sequence; the `jumps` view reads a reset as pending.
CREATE TABLE review_decisions_v2 (
    decision_id BIGINT PRIMARY KEY DEFAULT nextval('review_decision_ids'),
    jump_id TEXT NOT NULL,
    signal_sha256 TEXT NOT NULL,
    decision TEXT NOT NULL CHECK (decision IN ('accepted', 'rejected', 'reset')),
    reason TEXT,
    decided_by TEXT NOT NULL,
    decided_at TIMESTAMPTZ NOT NULL DEFAULT now(),
    method TEXT NOT NULL
);
INSERT INTO review_decisions_v2 SELECT decision_id, jump_id, signal_sha256, decision, reason, decided_by, decided_at, method
FROM review_decisions;
DROP TABLE review_decisions;
ALTER TABLE review_decisions_v2 RENAME TO review_decisions;

CREATE OR REPLACE VIEW jumps AS
WITH latest AS (
    SELECT *, row_number() OVER (
        PARTITION BY jump_id, signal_sha256 ORDER BY decided_at DESC, decision_id DESC) AS rank
    FROM review_decisions
),
in_force AS (SELECT * FROM latest WHERE rank = 1 AND decision <> 'reset')
SELECT d.jump_id, d.experiment_id, d.jump_index, d.t_release_s, d.t_touchdown_s, d.t_liftoff_s, d.t_apex_s,
       d.apex_m, d.flight_s, d.auto_flags,
       coalesce(l.decision, 'pending') AS decision, l.decided_by, l.decided_at, l.reason,
       l.method AS decision_method, d.t_bottom_s, d.t_catch_s, d.stance_s, d.touchdown_speed_m_per_s,
       d.release_m, d.liftoff_m, d.bottom_m, d.rise_m, d.ballistic_rise_m, d.note, d.segment,
       d.source_sha256, d.signal_sha256, d.first_line_no, d.last_line_no
FROM jump_detections d
LEFT JOIN in_force l ON l.jump_id = d.jump_id AND l.signal_sha256 = d.signal_sha256
WHERE NOT d.stale;
