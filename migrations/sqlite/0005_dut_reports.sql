-- `faults` held the Fault frames the DUT itself sent during a run; the faults the rig injects
-- are part of the run's spec. The column is named for what it holds, so that "faults" means
-- one thing.
ALTER TABLE runs RENAME COLUMN faults TO dut_reports;
