-- Does AD keep the jump height? heights_vs_ce gains the non-inferiority test of apex height against the
-- analysis plan's margin (analysis.height_margin_mm): H0 mean(AD) - mean(CE) <= -margin, one-sided, with
-- the same pooled or Welch variance as the row's difference test; `noninferior` is p < alpha (NULL when
-- no test was possible, `note` says why); equivalence_p_value is the TOST p on [-margin, +margin].
ALTER TABLE heights_vs_ce ADD COLUMN margin_mm DOUBLE;
ALTER TABLE heights_vs_ce ADD COLUMN noninferiority_p_value DOUBLE;
ALTER TABLE heights_vs_ce ADD COLUMN noninferior BOOLEAN;
ALTER TABLE heights_vs_ce ADD COLUMN equivalence_p_value DOUBLE;
