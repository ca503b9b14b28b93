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

-- Contract view (0007's, one row per experiment run of the current inputs) with one more reason to
-- leave a row out of the energy tables: a charge that is flagged stays out until a person accepts it
-- (status 'excluded_flagged_charge'; 'excluded_rejected_charge' once rejected), with a note that gives
-- the flag and both numbers. charge_flag / charge_decision say where each row's charge stands.
CREATE OR REPLACE VIEW experiments AS
WITH current_rows AS (
    SELECT e.* EXCLUDE (run),
           row_number() OVER (PARTITION BY e.experiment_id
                              ORDER BY e.date, e.sheet_path, e.line_no, e.source_sha256) AS run
    FROM experiments_raw e
    WHERE e.status = 'current'
), base AS (
    SELECT e.*,
           coalesce(c.charged_mah, e.sheet_charged_mah) AS charged_mah,
           c.source_sha256 AS current_charger_sha256,
           c.end_voltage_v AS charge_end_voltage_v,
           r.flag_reason AS charge_flag,
           r.decision AS charge_decision,
           r.counter_mah AS charge_counter_mah,
           r.integrated_mah AS charge_integrated_mah,
           r.decided_by AS charge_decided_by,
           r.decision_reason AS charge_decision_reason,
           f.a_mah + f.b_mah_per_min * e.duration_min AS passive_mah,
           f.fit_id,
           f.source_sha256 AS passive_sha256
    FROM current_rows e
    LEFT JOIN charges c ON c.path = e.charger_path AND c.status = 'current'
    LEFT JOIN charge_review r ON r.charger_sha256 = c.source_sha256 AND r.path = c.path
    LEFT JOIN passive_fit_current f ON TRUE
), corrected AS (
    SELECT *, charged_mah - passive_mah AS corrected_mah,
           coalesce(charge_decision, 'unflagged') IN ('unflagged', 'accepted') AS charge_usable,
           'counter ' || coalesce(format('{:g}', charge_counter_mah), '-') || ' mAh, integrated '
               || coalesce(format('{:.1f}', charge_integrated_mah), '-') || ' mAh' AS charge_numbers
    FROM base
)
SELECT experiment_id, condition_id, date, starts, jumps, duration_min, charged_mah, passive_mah,
       corrected_mah,
       CASE WHEN corrected_mah > 0 AND charge_usable
            THEN corrected_mah * 3.6 * conversion_voltage_v / jumps END AS joules_per_jump,
       CASE WHEN charge_decision = 'pending' THEN 'excluded_flagged_charge'
            WHEN charge_decision = 'rejected' THEN 'excluded_rejected_charge'
            WHEN charged_mah IS NULL THEN 'missing_charge'
            WHEN passive_mah IS NULL THEN 'missing_passive'
            WHEN corrected_mah <= 0 THEN 'excluded_nonpositive_charge'
            ELSE 'ok' END AS status,
       source_sha256,
       coalesce(current_charger_sha256, charger_sha256) AS charger_sha256,
       pot_sha256, plan_id, day, slot, unplanned, run, line_no, protocol_id, conversion_voltage_v,
       fit_id AS passive_fit_id, charge_end_voltage_v,
       CASE WHEN charge_decision = 'pending' THEN 'charge flagged: ' || charge_flag || ' (' || charge_numbers
                 || '): excluded until accepted (hopstudy review --accept-charge)'
            WHEN charge_decision = 'rejected' THEN 'charge rejected by ' || charge_decided_by || ' ('
                 || charge_decision_reason || '): ' || charge_flag || ' (' || charge_numbers || ')'
            WHEN charged_mah IS NULL THEN 'no charged_mah on the sheet and no charger log'
            WHEN passive_mah IS NULL THEN 'no passive-draw calibration ingested yet'
            WHEN corrected_mah <= 0 THEN 'corrected charge ' || round(corrected_mah, 3)
                 || ' mAh is not positive: excluded'
            WHEN charge_decision = 'accepted' THEN 'flagged charge accepted by ' || charge_decided_by || ' ('
                 || charge_flag || '): ' || charge_decision_reason || ' (' || charge_numbers || ')'
            WHEN charge_end_voltage_v IS NOT NULL AND storage_voltage_v IS NOT NULL
                 AND abs(charge_end_voltage_v - storage_voltage_v) > end_voltage_tolerance_v
            THEN 'charge ended at ' || round(charge_end_voltage_v, 3) || ' V, far from the '
                 || storage_voltage_v || ' V storage voltage' END AS note,
       notes,
       sheet_path, charger_path, pot_path, passive_sha256, inputs_sha256,
       charge_flag, charge_decision
FROM corrected;
