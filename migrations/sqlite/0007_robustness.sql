-- Each verdict's robustness: its signed margin, positive exactly when it passed (NULL for
-- verdicts stored before margins were). A run's robustness is a metric row like any other.
ALTER TABLE verdicts ADD COLUMN robustness REAL;
