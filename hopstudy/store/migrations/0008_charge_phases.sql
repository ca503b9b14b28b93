-- Charger logs as the charger means them (raw-formats sections 2-3).
-- Every charge keeps its counter, the current integrated over the same span, and why it is flagged
-- (counter and integral disagree, a zero or near-zero charge, a charge that ended far from the
-- protocol's storage voltage): `flag_reason` NULL means not flagged. A discharge export keeps the
-- evidence that it is one (`discharge_evidence`) and never a charged_mah.
ALTER TABLE charges ADD COLUMN counter_mah DOUBLE;
ALTER TABLE charges ADD COLUMN integrated_mah DOUBLE;
ALTER TABLE charges ADD COLUMN flag_reason TEXT;
ALTER TABLE charges ADD COLUMN discharge_evidence TEXT;

-- The phases of every run of a charger log, so anyone can see how a charge was made: consecutive
-- records of one mode (NULL for a LogView export), the line the counter was measured from
-- (`start_line`: past a stale first record, where the counter restarted), the counter's start and end
-- there, and the current integrated over that span (`current_10mA * 10` mA over the record intervals).
-- Keyed by the log's SHA-256; a superseded log's phases are marked 'stale', never deleted.
CREATE TABLE charge_phases (
    source_sha256 TEXT NOT NULL,
    run INTEGER NOT NULL,
    phase INTEGER NOT NULL,
    mode INTEGER,
    kind TEXT NOT NULL,
    first_line INTEGER NOT NULL,
    last_line INTEGER NOT NULL,
    start_line INTEGER NOT NULL,
    n_records INTEGER NOT NULL,
    start_time_s DOUBLE,
    end_time_s DOUBLE,
    first_count_mah DOUBLE,
    start_mah DOUBLE,
    end_mah DOUBLE,
    integrated_mah DOUBLE,
    restarted BOOLEAN NOT NULL,
    end_voltage_v DOUBLE,
    status TEXT NOT NULL DEFAULT 'current' CHECK (status IN ('current', 'stale'))
);

-- A person's decision on a flagged charge: appended, never overwritten, tied to the charger log's
-- SHA-256 and to the flag it was made on (a changed flag makes the charge pending again).
CREATE SEQUENCE charge_decision_ids START 1;

CREATE TABLE charge_decisions (
    decision_id BIGINT PRIMARY KEY DEFAULT nextval('charge_decision_ids'),
    charger_sha256 TEXT NOT NULL,
    decision TEXT NOT NULL CHECK (decision IN ('accepted', 'rejected')),
    reason TEXT NOT NULL,
    decided_by TEXT NOT NULL,
    decided_at TIMESTAMPTZ NOT NULL DEFAULT now(),
    flag_reason TEXT NOT NULL
);

-- Contract view: every current charge with its flag and the decision in force (the latest one made on
-- the flag the charge has now). decision is 'unflagged', 'pending', 'accepted' or 'rejected'.
CREATE VIEW charge_review AS
WITH latest AS (
    SELECT *, row_number() OVER (PARTITION BY charger_sha256, flag_reason
                                 ORDER BY decided_at DESC, decision_id DESC) AS rank
    FROM charge_decisions
)
SELECT c.source_sha256 AS charger_sha256, c.path, c.format, c.model, c.charged_mah, c.counter_mah,
       c.integrated_mah, c.end_voltage_v, c.flag_reason, c.charge_status, c.discharge_evidence,
       CASE WHEN c.flag_reason IS NULL THEN 'unflagged' ELSE coalesce(l.decision, 'pending') END AS decision,
       l.reason AS decision_reason, l.decided_by, l.decided_at, l.decision_id
FROM charges c
LEFT JOIN latest l ON l.charger_sha256 = c.source_sha256 AND l.flag_reason = c.flag_reason AND l.rank = 1
WHERE c.status = 'current';
