-- Each verdict's robustness (see migrations/sqlite/0007_robustness.sql).
ALTER TABLE verdicts ADD COLUMN robustness DOUBLE PRECISION;
