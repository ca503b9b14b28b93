-- Contract view (0008's: every current charge with its flag and the decision in force) with where the
-- charge stands in the study: `in_use` is TRUE while a current row of a current experiment sheet or a
-- current point of a current passive-draw calibration names the log's path. A log ingested before
-- its sheet, or one that a corrected sheet or calibration no longer names, is not in use: it is shown
-- apart and is not pending review, while the decisions made on it stay in force for its bytes.
CREATE OR REPLACE VIEW charge_review AS
WITH latest AS (
    SELECT *, row_number() OVER (PARTITION BY charger_sha256, flag_reason
                                 ORDER BY decided_at DESC, decision_id DESC) AS rank
    FROM charge_decisions
), named AS (
    SELECT e.charger_path AS path FROM experiments_raw e
    WHERE e.status = 'current' AND e.charger_path IS NOT NULL
      AND EXISTS (SELECT 1 FROM raw_files r WHERE r.sha256 = e.source_sha256 AND r.kind = 'sheet'
                  AND r.status = 'current')
    UNION
    SELECT p.charger_path FROM passive_calibrations p
    WHERE p.status = 'current' AND p.charger_path IS NOT NULL
      AND EXISTS (SELECT 1 FROM raw_files r WHERE r.sha256 = p.source_sha256 AND r.kind = 'passive'
                  AND r.status = 'current')
)
SELECT c.source_sha256 AS charger_sha256, c.path, c.format, c.model, c.charged_mah, c.counter_mah,
       c.integrated_mah, c.end_voltage_v, c.flag_reason, c.charge_status, c.discharge_evidence,
       CASE WHEN c.flag_reason IS NULL THEN 'unflagged' ELSE coalesce(l.decision, 'pending') END AS decision,
       l.reason AS decision_reason, l.decided_by, l.decided_at, l.decision_id,
       c.path IN (SELECT path FROM named) AS in_use
FROM charges c
LEFT JOIN latest l ON l.charger_sha256 = c.source_sha256 AND l.flag_reason = c.flag_reason AND l.rank = 1
WHERE c.status = 'current';
