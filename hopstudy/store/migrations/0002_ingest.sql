-- Raw files and everything ingested from them. Derived rows keep the source file's SHA-256;
-- a superseded file's rows are marked 'stale', never deleted.
CREATE SEQUENCE raw_file_ids START 1;

CREATE TABLE raw_files (
    raw_file_id BIGINT PRIMARY KEY DEFAULT nextval('raw_file_ids'),
    path TEXT NOT NULL,
    sha256 TEXT NOT NULL,
    kind TEXT NOT NULL CHECK (kind IN ('sheet', 'charger', 'passive', 'pot')),
    bytes BIGINT NOT NULL,
    lines_total BIGINT NOT NULL,
    lines_damaged BIGINT NOT NULL,
    ingested_at TIMESTAMPTZ NOT NULL DEFAULT now(),
    status TEXT NOT NULL CHECK (status IN ('current', 'superseded', 'error')),
    version INTEGER NOT NULL,
    experiment_id TEXT,
    note TEXT
);

CREATE TABLE damaged_lines (
    sha256 TEXT NOT NULL,
    line_no BIGINT NOT NULL,
    reason TEXT NOT NULL,
    excerpt TEXT
);

CREATE TABLE pot_logs (
    source_sha256 TEXT NOT NULL,
    path TEXT NOT NULL,
    experiment_id TEXT,
    started TEXT,
    rate_hz DOUBLE NOT NULL,
    counts_per_m DOUBLE NOT NULL,
    zero_counts DOUBLE NOT NULL,
    com_offset_m DOUBLE NOT NULL,
    has_mode BOOLEAN NOT NULL,
    n_samples BIGINT NOT NULL,
    n_segments INTEGER NOT NULL,
    n_dropped_packets BIGINT NOT NULL,
    lines_total BIGINT NOT NULL,
    lines_damaged BIGINT NOT NULL,
    header_lines INTEGER NOT NULL,
    status TEXT NOT NULL DEFAULT 'current' CHECK (status IN ('current', 'stale')),
    ingested_at TIMESTAMPTZ NOT NULL DEFAULT now()
);

-- Samples as read (compact); the contract view `pot_samples` adds experiment_id, t_s, height_m and
-- com_m from the log's header and its per-segment time offsets.
CREATE TABLE pot_sample_rows (
    source_sha256 TEXT NOT NULL,
    segment INTEGER NOT NULL,
    seq INTEGER NOT NULL,
    t_ms BIGINT NOT NULL,
    counts INTEGER NOT NULL,
    mode SMALLINT,
    line_no INTEGER NOT NULL
);

-- t_s = t_ms / 1000 + offset_s: 0 for segment 0; after a reboot, the previous segment's last t_s + 1 ms.
CREATE TABLE pot_segments (
    source_sha256 TEXT NOT NULL,
    segment INTEGER NOT NULL,
    offset_s DOUBLE NOT NULL,
    first_line_no INTEGER NOT NULL,
    n_samples BIGINT NOT NULL
);

CREATE VIEW pot_samples AS
SELECT s.source_sha256, l.experiment_id, s.segment, s.seq, s.t_ms, s.t_ms / 1000.0 + g.offset_s AS t_s, s.counts,
       (s.counts - l.zero_counts) / l.counts_per_m AS height_m,
       (s.counts - l.zero_counts) / l.counts_per_m + l.com_offset_m AS com_m,
       s.mode, s.line_no
FROM pot_sample_rows s
JOIN (SELECT DISTINCT ON (source_sha256) * FROM pot_logs) l ON l.source_sha256 = s.source_sha256
JOIN pot_segments g ON g.source_sha256 = s.source_sha256 AND g.segment = s.segment;

CREATE TABLE pot_gaps (
    source_sha256 TEXT NOT NULL,
    segment INTEGER NOT NULL,
    t_before_s DOUBLE NOT NULL,
    t_after_s DOUBLE NOT NULL,
    missing_packets BIGINT NOT NULL,
    damaged_lines BIGINT NOT NULL
);

CREATE TABLE charges (
    source_sha256 TEXT NOT NULL,
    path TEXT NOT NULL,
    format TEXT NOT NULL CHECK (format IN ('icharger', 'logview')),
    model TEXT,
    channel INTEGER,
    cell_slots INTEGER,
    n_records BIGINT NOT NULL,
    n_runs INTEGER NOT NULL,
    n_charge_phases INTEGER NOT NULL,
    charge_start_mah DOUBLE,
    charge_end_mah DOUBLE,
    charged_mah DOUBLE,
    end_voltage_v DOUBLE,
    charge_status TEXT NOT NULL,
    status TEXT NOT NULL DEFAULT 'current' CHECK (status IN ('current', 'stale')),
    ingested_at TIMESTAMPTZ NOT NULL DEFAULT now()
);

CREATE SEQUENCE passive_fit_ids START 1;

CREATE TABLE passive_fits (
    fit_id BIGINT PRIMARY KEY DEFAULT nextval('passive_fit_ids'),
    source_sha256 TEXT NOT NULL,
    path TEXT NOT NULL,
    a_mah DOUBLE NOT NULL,
    b_mah_per_min DOUBLE NOT NULL,
    r_squared DOUBLE NOT NULL,
    se_a DOUBLE,
    se_b DOUBLE,
    n INTEGER NOT NULL,
    duration_min DOUBLE NOT NULL,
    predicted_mah DOUBLE NOT NULL,
    pi_low DOUBLE,
    pi_high DOUBLE,
    protocol_id TEXT,
    status TEXT NOT NULL DEFAULT 'current' CHECK (status IN ('current', 'stale')),
    ingested_at TIMESTAMPTZ NOT NULL DEFAULT now()
);

CREATE TABLE passive_calibrations (
    source_sha256 TEXT NOT NULL,
    line_no INTEGER NOT NULL,
    date DATE,
    duration_min DOUBLE NOT NULL,
    charged_mah DOUBLE NOT NULL,
    charger_path TEXT,
    charger_sha256 TEXT,
    notes TEXT,
    status TEXT NOT NULL DEFAULT 'current' CHECK (status IN ('current', 'stale'))
);

CREATE TABLE experiments_raw (
    source_sha256 TEXT NOT NULL,
    line_no INTEGER NOT NULL,
    experiment_id TEXT NOT NULL,
    run INTEGER NOT NULL,
    date DATE NOT NULL,
    starts INTEGER NOT NULL,
    jumps INTEGER NOT NULL,
    duration_min DOUBLE NOT NULL,
    sheet_charged_mah DOUBLE,
    charger_path TEXT,
    charger_sha256 TEXT,
    pot_path TEXT,
    pot_sha256 TEXT,
    rail_ok BOOLEAN,
    oiled BOOLEAN,
    notes TEXT,
    unplanned BOOLEAN NOT NULL,
    plan_id TEXT,
    day INTEGER,
    slot INTEGER,
    condition_id TEXT,
    protocol_id TEXT,
    conversion_voltage_v DOUBLE NOT NULL,
    storage_voltage_v DOUBLE,
    end_voltage_tolerance_v DOUBLE,
    status TEXT NOT NULL DEFAULT 'current' CHECK (status IN ('current', 'stale'))
);

-- The passive-draw fit in force: the newest current one.
CREATE VIEW passive_fit_current AS
SELECT * FROM passive_fits WHERE status = 'current' ORDER BY ingested_at DESC, fit_id DESC LIMIT 1;

-- Contract view: one row per experiment run, energy computed from the charge, the fit in force
-- and the protocol's conversion voltage recorded with the row.
CREATE VIEW experiments AS
WITH base AS (
    SELECT e.*,
           coalesce(c.charged_mah, e.sheet_charged_mah) AS charged_mah,
           c.source_sha256 AS current_charger_sha256,
           c.end_voltage_v AS charge_end_voltage_v,
           f.a_mah + f.b_mah_per_min * e.duration_min AS passive_mah,
           f.fit_id
    FROM experiments_raw e
    LEFT JOIN charges c ON c.path = e.charger_path AND c.status = 'current'
    LEFT JOIN passive_fit_current f ON TRUE
), corrected AS (
    SELECT *, charged_mah - passive_mah AS corrected_mah FROM base
)
SELECT experiment_id, condition_id, date, starts, jumps, duration_min, charged_mah, passive_mah,
       corrected_mah,
       CASE WHEN status = 'current' AND corrected_mah > 0
            THEN corrected_mah * 3.6 * conversion_voltage_v / jumps END AS joules_per_jump,
       CASE WHEN status <> 'current' THEN 'stale'
            WHEN charged_mah IS NULL THEN 'missing_charge'
            WHEN passive_mah IS NULL THEN 'missing_passive'
            WHEN corrected_mah <= 0 THEN 'excluded_nonpositive_charge'
            ELSE 'ok' END AS status,
       source_sha256,
       coalesce(current_charger_sha256, charger_sha256) AS charger_sha256,
       pot_sha256, plan_id, day, slot, unplanned, run, line_no, protocol_id, conversion_voltage_v,
       fit_id AS passive_fit_id, charge_end_voltage_v,
       CASE WHEN status <> 'current' THEN 'superseded by a newer version of the sheet'
            WHEN charged_mah IS NULL THEN 'no charged_mah on the sheet and no charger log'
            WHEN passive_mah IS NULL THEN 'no passive-draw calibration ingested yet'
            WHEN corrected_mah <= 0 THEN 'corrected charge ' || round(corrected_mah, 3)
                 || ' mAh is not positive: excluded'
            WHEN charge_end_voltage_v IS NOT NULL AND storage_voltage_v IS NOT NULL
                 AND abs(charge_end_voltage_v - storage_voltage_v) > end_voltage_tolerance_v
            THEN 'charge ended at ' || round(charge_end_voltage_v, 3) || ' V, far from the '
                 || storage_voltage_v || ' V storage voltage' END AS note,
       notes
FROM corrected;
