-- Results of `hopstudy analyze`: one row in analysis_runs per run (kept as history); the result
-- tables hold the rows of the newest run only (replaced per run), each row naming its run.
-- Energies are joules per jump; heights metres (diff_mm in millimetres). A row that could not be
-- computed says why in `note`; `input_ids` lists the experiment (or jump) ids it was computed from;
-- `exploratory` is true when the analysis was not in the protocol's planned list.
CREATE TABLE analysis_runs (
    analysis_run_id TEXT PRIMARY KEY,
    created_at TIMESTAMPTZ NOT NULL,
    input_hash TEXT NOT NULL,
    protocol_id TEXT,
    data_protocol_id TEXT,
    hopstudy_version TEXT NOT NULL,
    alpha DOUBLE NOT NULL,
    two_sample_procedure TEXT NOT NULL,
    pool_ad_coefficients BOOLEAN NOT NULL,
    p_adjust VARCHAR[],
    planned VARCHAR[],
    bootstrap_seed BIGINT,
    n_boot INTEGER,
    n_experiments_used INTEGER NOT NULL,
    n_experiments_excluded INTEGER NOT NULL,
    n_jumps_used INTEGER NOT NULL,
    elapsed_s DOUBLE,
    tables_json TEXT
);

CREATE TABLE table1_anova (
    foot_radius_m DOUBLE, extension_stiffness_n_per_m DOUBLE, extension_gain DOUBLE,
    k_groups INTEGER, n_total INTEGER,
    ad_coefficients_kg_per_s DOUBLE[], group_n INTEGER[], group_means DOUBLE[], group_sds DOUBLE[],
    group_ses DOUBLE[],
    f_statistic DOUBLE, df_between INTEGER, df_within INTEGER,
    ss_between DOUBLE, ss_within DOUBLE, ms_between DOUBLE, ms_within DOUBLE,
    p_value DOUBLE, p_holm DOUBLE, p_bh DOUBLE,
    eta_squared DOUBLE, omega_squared DOUBLE, omega_squared_ci_low DOUBLE, omega_squared_ci_high DOUBLE,
    significant BOOLEAN, note TEXT, input_ids VARCHAR[], exploratory BOOLEAN, analysis_run_id TEXT
);

CREATE TABLE table2_pooled (
    foot_radius_m DOUBLE, extension_stiffness_n_per_m DOUBLE, extension_gain DOUBLE,
    n_ad INTEGER, n_ce INTEGER, mean_ad DOUBLE, mean_ce DOUBLE, sd_ad DOUBLE, sd_ce DOUBLE,
    se_ad DOUBLE, se_ce DOUBLE,
    f_statistic DOUBLE, f_df_num INTEGER, f_df_den INTEGER, f_test_p DOUBLE,
    test TEXT, t_statistic DOUBLE, df DOUBLE, p_value DOUBLE,
    student_t_statistic DOUBLE, student_df DOUBLE, student_p_value DOUBLE,
    welch_t_statistic DOUBLE, welch_df DOUBLE, welch_p_value DOUBLE,
    mean_diff DOUBLE, mean_diff_ci_low DOUBLE, mean_diff_ci_high DOUBLE,
    hedges_g DOUBLE, hedges_g_ci_low DOUBLE, hedges_g_ci_high DOUBLE, cohens_d DOUBLE,
    p_holm DOUBLE, p_bh DOUBLE,
    significant BOOLEAN, note TEXT, input_ids VARCHAR[], exploratory BOOLEAN, analysis_run_id TEXT
);

-- Table 3 has Table 2's columns with the AD coefficient beside the design.
CREATE TABLE table3_pairwise AS
SELECT foot_radius_m, extension_stiffness_n_per_m, extension_gain,
       CAST(NULL AS DOUBLE) AS ad_coefficient_kg_per_s, CAST(NULL AS DOUBLE) AS ad_gain,
       * EXCLUDE (foot_radius_m, extension_stiffness_n_per_m, extension_gain)
FROM table2_pooled LIMIT 0;

-- Table 4: Table 2's columns plus the savings and their Fieller (ci_*), delta and bootstrap CIs.
CREATE TABLE table4_savings AS
SELECT foot_radius_m, extension_stiffness_n_per_m, mean_ce, mean_ad,
       CAST(NULL AS DOUBLE) AS savings_pct, CAST(NULL AS DOUBLE) AS ci_low_pct,
       CAST(NULL AS DOUBLE) AS ci_high_pct, extension_gain, n_ce, n_ad, sd_ce, sd_ad, se_ce, se_ad,
       CAST(NULL AS TEXT) AS ci_method, CAST(NULL AS DOUBLE) AS confidence,
       CAST(NULL AS DOUBLE) AS fieller_g, CAST(NULL AS DOUBLE) AS delta_se_pct,
       CAST(NULL AS DOUBLE) AS delta_low_pct, CAST(NULL AS DOUBLE) AS delta_high_pct,
       CAST(NULL AS DOUBLE) AS bootstrap_low_pct, CAST(NULL AS DOUBLE) AS bootstrap_high_pct,
       CAST(NULL AS BIGINT) AS bootstrap_seed, CAST(NULL AS INTEGER) AS n_boot,
       * EXCLUDE (foot_radius_m, extension_stiffness_n_per_m, extension_gain, n_ad, n_ce, mean_ad, mean_ce,
                  sd_ad, sd_ce, se_ad, se_ce)
FROM table2_pooled LIMIT 0;

CREATE TABLE savings_by_ad AS
SELECT foot_radius_m, extension_stiffness_n_per_m, extension_gain,
       CAST(NULL AS DOUBLE) AS ad_coefficient_kg_per_s, CAST(NULL AS DOUBLE) AS ad_gain,
       * EXCLUDE (foot_radius_m, extension_stiffness_n_per_m, extension_gain)
FROM table4_savings LIMIT 0;

-- family: 'foot_size_ad' (per AD coefficient and pooled rows) or 'foot_size_ce'; p_holm/p_bh within it.
CREATE TABLE table5_foot_size (
    extension_stiffness_n_per_m DOUBLE, extension_gain DOUBLE,
    ad_coefficient_kg_per_s DOUBLE, ad_gain DOUBLE, controller TEXT, pooled BOOLEAN,
    foot_large_m DOUBLE, foot_small_m DOUBLE,
    n_large INTEGER, n_small INTEGER, mean_large DOUBLE, mean_small DOUBLE, sd_large DOUBLE,
    sd_small DOUBLE, se_large DOUBLE, se_small DOUBLE,
    f_statistic DOUBLE, f_df_num INTEGER, f_df_den INTEGER, f_test_p DOUBLE,
    test TEXT, t_statistic DOUBLE, df DOUBLE, p_value DOUBLE,
    student_t_statistic DOUBLE, student_df DOUBLE, student_p_value DOUBLE,
    welch_t_statistic DOUBLE, welch_df DOUBLE, welch_p_value DOUBLE,
    mean_diff DOUBLE, mean_diff_ci_low DOUBLE, mean_diff_ci_high DOUBLE,
    hedges_g DOUBLE, hedges_g_ci_low DOUBLE, hedges_g_ci_high DOUBLE, cohens_d DOUBLE,
    family TEXT, p_holm DOUBLE, p_bh DOUBLE,
    significant BOOLEAN, note TEXT, input_ids VARCHAR[], exploratory BOOLEAN, analysis_run_id TEXT
);

CREATE TABLE pooled_by_stiffness AS
SELECT extension_stiffness_n_per_m, extension_gain, n_ad, n_ce, mean_ad, mean_ce, sd_ad, sd_ce, se_ad, se_ce,
       savings_pct, ci_low_pct, ci_high_pct,
       * EXCLUDE (foot_radius_m, extension_stiffness_n_per_m, extension_gain, n_ad, n_ce, mean_ad, mean_ce,
                  sd_ad, sd_ce, se_ad, se_ce, savings_pct, ci_low_pct, ci_high_pct, ci_method, confidence, fieller_g,
                  delta_se_pct, delta_low_pct, delta_high_pct, bootstrap_low_pct,
                  bootstrap_high_pct, bootstrap_seed, n_boot)
FROM table4_savings LIMIT 0;

-- input_ids are jump ids; n_ad / n_ce count accepted jumps, n_experiments_* the experiments they came from.
CREATE TABLE heights_vs_ce (
    foot_radius_m DOUBLE, extension_stiffness_n_per_m DOUBLE, extension_gain DOUBLE,
    ad_coefficient_kg_per_s DOUBLE, ad_gain DOUBLE,
    n_ad INTEGER, n_ce INTEGER, n_experiments_ad INTEGER, n_experiments_ce INTEGER,
    mean_apex_ad_m DOUBLE, mean_apex_ce_m DOUBLE, sd_apex_ad_m DOUBLE, sd_apex_ce_m DOUBLE,
    se_apex_ad_m DOUBLE, se_apex_ce_m DOUBLE,
    diff_mm DOUBLE, diff_ci_low_mm DOUBLE, diff_ci_high_mm DOUBLE,
    f_statistic DOUBLE, f_df_num INTEGER, f_df_den INTEGER, f_test_p DOUBLE,
    test TEXT, t_statistic DOUBLE, df DOUBLE, p_value DOUBLE,
    student_t_statistic DOUBLE, student_df DOUBLE, student_p_value DOUBLE,
    welch_t_statistic DOUBLE, welch_df DOUBLE, welch_p_value DOUBLE,
    hedges_g DOUBLE, hedges_g_ci_low DOUBLE, hedges_g_ci_high DOUBLE, cohens_d DOUBLE,
    p_holm DOUBLE, p_bh DOUBLE,
    significant BOOLEAN, note TEXT, input_ids VARCHAR[], exploratory BOOLEAN, analysis_run_id TEXT
);

-- scope: 'condition' (within one condition), 'overall' (all experiments as they are) or
-- 'overall_within_condition' (each experiment minus its condition's mean, so conditions do not confound).
CREATE TABLE several_starts (
    scope TEXT, condition_id TEXT, code TEXT, foot_radius_m DOUBLE, extension_stiffness_n_per_m DOUBLE,
    controller TEXT, ad_coefficient_kg_per_s DOUBLE,
    n_several INTEGER, n_one INTEGER, mean_several DOUBLE, mean_one DOUBLE, sd_several DOUBLE,
    sd_one DOUBLE, se_several DOUBLE, se_one DOUBLE,
    f_statistic DOUBLE, f_df_num INTEGER, f_df_den INTEGER, f_test_p DOUBLE,
    test TEXT, t_statistic DOUBLE, df DOUBLE, p_value DOUBLE,
    student_t_statistic DOUBLE, student_df DOUBLE, student_p_value DOUBLE,
    welch_t_statistic DOUBLE, welch_df DOUBLE, welch_p_value DOUBLE,
    mean_diff DOUBLE, mean_diff_ci_low DOUBLE, mean_diff_ci_high DOUBLE,
    hedges_g DOUBLE, hedges_g_ci_low DOUBLE, hedges_g_ci_high DOUBLE, cohens_d DOUBLE,
    p_holm DOUBLE, p_bh DOUBLE,
    significant BOOLEAN, note TEXT, input_ids VARCHAR[], exploratory BOOLEAN, analysis_run_id TEXT
);

-- Jumps of every non-stale experiment of the condition; accepted_used counts the accepted jumps of
-- experiments with status 'ok' (the ones heights_vs_ce uses).
CREATE TABLE accepted_jump_counts (
    condition_id TEXT, code TEXT, foot_radius_m DOUBLE, extension_stiffness_n_per_m DOUBLE,
    extension_gain DOUBLE, controller TEXT, ad_coefficient_kg_per_s DOUBLE, ad_gain DOUBLE,
    n_experiments INTEGER, n_experiments_ok INTEGER,
    detected INTEGER, accepted INTEGER, rejected INTEGER, pending INTEGER, accepted_used INTEGER,
    accepted_share DOUBLE,
    note TEXT, input_ids VARCHAR[], exploratory BOOLEAN, analysis_run_id TEXT
);

-- kind 'check': one of the paper's predictions (section 3.3) stated as holds / does not hold with
-- the numbers in `evidence`; kind 'condition': simulator predictions beside the measured mean.
CREATE TABLE predictions_vs_results (
    kind TEXT, prediction TEXT, statement TEXT, verdict TEXT, holds BOOLEAN, evidence TEXT,
    p_value DOUBLE,
    condition_id TEXT, code TEXT, foot_radius_m DOUBLE, extension_stiffness_n_per_m DOUBLE,
    controller TEXT, ad_coefficient_kg_per_s DOUBLE,
    n INTEGER, measured_mean_j DOUBLE, measured_sd_j DOUBLE, measured_se_j DOUBLE,
    predicted_j DOUBLE, calibrated_j DOUBLE, calibration_offset_j DOUBLE,
    diff_predicted_j DOUBLE, diff_calibrated_j DOUBLE,
    measured_savings_pct DOUBLE, predicted_savings_pct DOUBLE,
    prediction_run_id TEXT, prediction_mode TEXT,
    note TEXT, input_ids VARCHAR[], exploratory BOOLEAN, analysis_run_id TEXT
);

CREATE TABLE whole_design_anova (
    term TEXT, sum_sq DOUBLE, df DOUBLE, f_statistic DOUBLE, p_value DOUBLE,
    partial_eta_squared DOUBLE, n_obs INTEGER, anova_type INTEGER, response TEXT,
    note TEXT, input_ids VARCHAR[], exploratory BOOLEAN, analysis_run_id TEXT
);

-- One row per fixed effect; the model-level figures (day variance, boundary check) repeat on each.
CREATE TABLE mixed_model (
    term TEXT, estimate DOUBLE, std_error DOUBLE, z DOUBLE, p_value DOUBLE, ci_low DOUBLE,
    ci_high DOUBLE, ols_estimate DOUBLE,
    day_variance DOUBLE, residual_variance DOUBLE, day_share DOUBLE, n_obs INTEGER, n_days INTEGER,
    converged BOOLEAN, boundary BOOLEAN, lrt_statistic DOUBLE, lrt_p_value DOUBLE,
    max_abs_diff_vs_ols DOUBLE, formula TEXT, fit_warnings TEXT,
    note TEXT, input_ids VARCHAR[], exploratory BOOLEAN, analysis_run_id TEXT
);

-- comparison 'ad_pooled' (table 2/4: every AD coefficient run n times, pooled, vs CE run n times) or
-- 'per_ad_coefficient' (table 3: one AD condition vs CE, SD pooled within the AD conditions).
-- n_per_condition_needed is the experiments per condition for target_power; achieved_power is the
-- power the study had with its actual n_ce and n_ad.
CREATE TABLE power_analysis (
    foot_radius_m DOUBLE, extension_stiffness_n_per_m DOUBLE, extension_gain DOUBLE, comparison TEXT,
    savings_pct DOUBLE, target_power DOUBLE, alpha DOUBLE,
    mean_ce DOUBLE, sd_ce DOUBLE, sd_ad DOUBLE, effect_size_d DOUBLE,
    n_per_condition_needed INTEGER, n_ce_needed INTEGER, n_ad_needed INTEGER, power_at_needed DOUBLE,
    n_ce INTEGER, n_ad INTEGER, achieved_power DOUBLE, observed_savings_pct DOUBLE,
    method TEXT, note TEXT, input_ids VARCHAR[], exploratory BOOLEAN, analysis_run_id TEXT
);
