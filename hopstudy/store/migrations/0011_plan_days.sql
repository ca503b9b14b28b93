-- The date each day of a plan is to run on (plans made with a start date); an undated plan has no rows.
CREATE TABLE plan_days (
    plan_id TEXT NOT NULL REFERENCES plans (plan_id),
    day INTEGER NOT NULL,
    date DATE NOT NULL,
    PRIMARY KEY (plan_id, day)
);
