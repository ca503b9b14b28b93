-- One current truth. The contract views show the current version of every input only; superseded
-- versions stay in the tables (status 'stale' / 'superseded') and are seen through the history view
-- `experiment_versions` and `raw_files`. Nothing a view shows depends on the order files were
-- ingested in: runs are numbered by date, sheet and line, and the passive-draw fit in force is the
-- current calibration file with the latest calibration date.

ALTER TABLE raw_files ADD COLUMN superseded_at TIMESTAMPTZ;

UPDATE raw_files AS r SET superseded_at = (
    SELECT min(n.ingested_at) FROM raw_files n WHERE n.path = r.path AND n.version > r.version)
WHERE r.status = 'superseded';

-- Each experiment row records the sheet it came from, when it was written and when a newer version of
-- its inputs (the sheet, its charger log or its pot log) replaced it, and a hash of those inputs.
ALTER TABLE experiments_raw ADD COLUMN sheet_path TEXT;
ALTER TABLE experiments_raw ADD COLUMN ingested_at TIMESTAMPTZ;
ALTER TABLE experiments_raw ADD COLUMN superseded_at TIMESTAMPTZ;
ALTER TABLE experiments_raw ADD COLUMN inputs_sha256 TEXT;

UPDATE experiments_raw AS e SET
    sheet_path = (SELECT min(r.path) FROM raw_files r WHERE r.sha256 = e.source_sha256 AND r.kind = 'sheet'),
    ingested_at = (SELECT min(r.ingested_at) FROM raw_files r WHERE r.sha256 = e.source_sha256 AND r.kind = 'sheet');

UPDATE experiments_raw AS e SET superseded_at = (
    SELECT max(r.superseded_at) FROM raw_files r WHERE r.sha256 = e.source_sha256 AND r.kind = 'sheet')
WHERE e.status = 'stale';

-- What makes one version of an experiment's inputs: its sheet cells and the bytes of its logs.
CREATE OR REPLACE MACRO experiment_inputs_sha256(experiment_id, date, starts, jumps, duration_min,
                                                 sheet_charged_mah, charger_sha256, pot_sha256, notes,
                                                 condition_id) AS
    sha256(concat_ws('|', experiment_id, CAST(date AS VARCHAR), CAST(starts AS VARCHAR), CAST(jumps AS VARCHAR),
                     CAST(duration_min AS VARCHAR), coalesce(CAST(sheet_charged_mah AS VARCHAR), ''),
                     coalesce(charger_sha256, ''), coalesce(pot_sha256, ''), coalesce(notes, ''),
                     coalesce(condition_id, '')));

UPDATE experiments_raw SET inputs_sha256 = experiment_inputs_sha256(experiment_id, date, starts, jumps,
    duration_min, sheet_charged_mah, charger_sha256, pot_sha256, notes, condition_id);

-- The passive-draw fit in force: of the current calibration files, the one whose newest calibration
-- is latest (then by path), so the choice does not depend on which file was ingested last.
CREATE OR REPLACE VIEW passive_fit_current AS
SELECT f.* FROM passive_fits f
LEFT JOIN (SELECT source_sha256, max(date) AS last_calibrated FROM passive_calibrations
           WHERE status = 'current' GROUP BY source_sha256) d ON d.source_sha256 = f.source_sha256
WHERE f.status = 'current'
ORDER BY d.last_calibrated DESC NULLS LAST, f.path DESC, f.source_sha256 DESC
LIMIT 1;

-- Contract view: one row per experiment run of the current inputs. Energy is computed from the
-- current charge, the fit in force and the protocol's conversion voltage recorded with the row.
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
           f.a_mah + f.b_mah_per_min * e.duration_min AS passive_mah,
           f.fit_id,
           f.source_sha256 AS passive_sha256
    FROM current_rows e
    LEFT JOIN charges c ON c.path = e.charger_path AND c.status = 'current'
    LEFT JOIN passive_fit_current f ON TRUE
), corrected AS (
    SELECT *, charged_mah - passive_mah AS corrected_mah FROM base
)
SELECT experiment_id, condition_id, date, starts, jumps, duration_min, charged_mah, passive_mah,
       corrected_mah,
       CASE WHEN corrected_mah > 0 THEN corrected_mah * 3.6 * conversion_voltage_v / jumps END AS joules_per_jump,
       CASE WHEN charged_mah IS NULL THEN 'missing_charge'
            WHEN passive_mah IS NULL THEN 'missing_passive'
            WHEN corrected_mah <= 0 THEN 'excluded_nonpositive_charge'
            ELSE 'ok' END AS status,
       source_sha256,
       coalesce(current_charger_sha256, charger_sha256) AS charger_sha256,
       pot_sha256, plan_id, day, slot, unplanned, run, line_no, protocol_id, conversion_voltage_v,
       fit_id AS passive_fit_id, charge_end_voltage_v,
       CASE WHEN charged_mah IS NULL THEN 'no charged_mah on the sheet and no charger log'
            WHEN passive_mah IS NULL THEN 'no passive-draw calibration ingested yet'
            WHEN corrected_mah <= 0 THEN 'corrected charge ' || round(corrected_mah, 3)
                 || ' mAh is not positive: excluded'
            WHEN charge_end_voltage_v IS NOT NULL AND storage_voltage_v IS NOT NULL
                 AND abs(charge_end_voltage_v - storage_voltage_v) > end_voltage_tolerance_v
            THEN 'charge ended at ' || round(charge_end_voltage_v, 3) || ' V, far from the '
                 || storage_voltage_v || ' V storage voltage' END AS note,
       notes,
       sheet_path, charger_path, pot_path, passive_sha256, inputs_sha256
FROM corrected;

-- History: every version of every experiment's inputs (sheet row, charger log, pot log). A new
-- version of a sheet that leaves a row as it was does not make a new version of that experiment.
CREATE OR REPLACE VIEW experiment_versions AS
WITH rows AS (
    SELECT e.*,
           coalesce(c.charged_mah, e.sheet_charged_mah) AS charged_mah,
           CASE WHEN lag(e.inputs_sha256) OVER w IS DISTINCT FROM e.inputs_sha256 THEN 1 ELSE 0 END AS changed
    FROM experiments_raw e
    LEFT JOIN (SELECT DISTINCT ON (source_sha256) source_sha256, charged_mah FROM charges
               ORDER BY source_sha256, ingested_at DESC) c ON c.source_sha256 = e.charger_sha256
    WINDOW w AS (PARTITION BY e.experiment_id, e.sheet_path ORDER BY e.ingested_at, e.line_no, e.source_sha256)
), numbered AS (
    SELECT *, sum(changed) OVER (PARTITION BY experiment_id, sheet_path
                                 ORDER BY ingested_at, line_no, source_sha256
                                 ROWS UNBOUNDED PRECEDING) AS version
    FROM rows
)
SELECT experiment_id, sheet_path, CAST(version AS INTEGER) AS version,
       CASE WHEN bool_or(status = 'current') THEN 'current' ELSE 'superseded' END AS status,
       min(ingested_at) AS ingested_at,
       CASE WHEN bool_or(status = 'current') THEN NULL ELSE max(superseded_at) END AS superseded_at,
       arg_max(source_sha256, ingested_at) AS sheet_sha256,
       arg_max(line_no, ingested_at) AS line_no,
       any_value(inputs_sha256) AS inputs_sha256,
       any_value(charger_path) AS charger_path, any_value(charger_sha256) AS charger_sha256,
       any_value(pot_path) AS pot_path, any_value(pot_sha256) AS pot_sha256,
       any_value(date) AS date, any_value(starts) AS starts, any_value(jumps) AS jumps,
       any_value(duration_min) AS duration_min, any_value(charged_mah) AS charged_mah,
       any_value(condition_id) AS condition_id
FROM numbered
GROUP BY experiment_id, sheet_path, version;

-- What a pot log's detections were made with (expected jumps, start mark, thresholds, hopstudy
-- version): `hopstudy jumps` segments again only the logs whose bytes or key changed.
ALTER TABLE jump_detections ADD COLUMN segmentation_key TEXT;
