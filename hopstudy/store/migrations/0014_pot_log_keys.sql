-- Pot samples carry a small integer key per pot log instead of the log's 64-character SHA-256 on every
-- row (a study holds tens of millions of samples); `pot_log_keys` names each key's SHA-256, so every
-- sample still traces back to its raw file's bytes through pot_logs and raw_files. Keys are never
-- reused; the ingest gives a new log the next number (one key per SHA-256: a log's samples are stored
-- once). The contract view `pot_samples` reads as before, DESCRIBE included (so no UNIQUE on the SHA-256,
-- which the view's column would show).
CREATE TABLE pot_log_keys (
    pot_log_key INTEGER PRIMARY KEY,
    source_sha256 TEXT NOT NULL
);

INSERT INTO pot_log_keys
SELECT row_number() OVER (ORDER BY first_row, source_sha256)::INTEGER, source_sha256
FROM (
    SELECT source_sha256, min(first_row) AS first_row FROM (
        SELECT source_sha256, min(rowid) AS first_row FROM pot_sample_rows GROUP BY source_sha256
        UNION ALL
        SELECT source_sha256, NULL FROM pot_logs
    ) GROUP BY source_sha256
);

CREATE TABLE pot_sample_rows_keyed (
    pot_log_key INTEGER NOT NULL,
    segment INTEGER NOT NULL,
    seq INTEGER NOT NULL,
    t_ms BIGINT NOT NULL,
    counts INTEGER NOT NULL,
    mode SMALLINT,
    line_no INTEGER NOT NULL
);

INSERT INTO pot_sample_rows_keyed
SELECT k.pot_log_key, s.segment, s.seq, s.t_ms, s.counts, s.mode, s.line_no
FROM pot_sample_rows s JOIN pot_log_keys k ON k.source_sha256 = s.source_sha256
ORDER BY s.rowid;

DROP VIEW pot_samples;
DROP TABLE pot_sample_rows;
ALTER TABLE pot_sample_rows_keyed RENAME TO pot_sample_rows;

CREATE VIEW pot_samples AS
SELECT k.source_sha256, l.experiment_id, s.segment, s.seq, s.t_ms, s.t_ms / 1000.0 + g.offset_s AS t_s, s.counts,
       (s.counts - l.zero_counts) / l.counts_per_m AS height_m,
       (s.counts - l.zero_counts) / l.counts_per_m + l.com_offset_m AS com_m,
       s.mode, s.line_no
FROM pot_sample_rows s
JOIN pot_log_keys k ON k.pot_log_key = s.pot_log_key
JOIN (SELECT DISTINCT ON (source_sha256) * FROM pot_logs) l ON l.source_sha256 = k.source_sha256
JOIN pot_segments g ON g.source_sha256 = k.source_sha256 AND g.segment = s.segment;
