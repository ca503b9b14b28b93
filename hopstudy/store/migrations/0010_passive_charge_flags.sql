-- A passive-draw calibration point whose charger log's charge is flagged stays out of the fit until a
-- person accepts the charge (and for good once it is rejected): `excluded_reason` says why a point is
-- out (NULL: the point is in the fit). A decision on the charge re-fits every calibration naming it.
ALTER TABLE passive_calibrations ADD COLUMN excluded_reason TEXT;
