-- Every good record of a charger log, one row per record, keyed by the log's SHA-256 and line number
-- (with `damaged_lines` and the log's header/blank lines this accounts for every raw line).
-- OpenFormat records are scaled to units; mode-128/130 records (internal resistance) keep only
-- channel, mode and time, with their other fields as written in raw_fields, and never a capacity.
-- LogView CSV rows fill time_s, battery_v, current_a and capacity_mah; the rest is NULL.
-- A superseded log's records are marked 'stale', never deleted.
CREATE TABLE charger_records (
    source_sha256 TEXT NOT NULL,
    line_no INTEGER NOT NULL,
    run INTEGER NOT NULL,
    channel INTEGER,
    mode INTEGER,
    time_s DOUBLE,
    current_a DOUBLE,
    input_v DOUBLE,
    battery_v DOUBLE,
    capacity_mah DOUBLE,
    int_temp_c DOUBLE,
    ext_temp_c DOUBLE,
    cell_mv INTEGER[],
    raw_fields INTEGER[],
    status TEXT NOT NULL DEFAULT 'current' CHECK (status IN ('current', 'stale'))
);
