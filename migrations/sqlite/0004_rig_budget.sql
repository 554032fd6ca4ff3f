-- Real-time runs are held to the rig's own timing budget (rig/src/budget.rs).
--
-- `invalid`: why the DUT was not judged (the rig broke its budget: "the rig's loop woke 99.8 ms
-- late at t = 8.41 s (budget 20.4 ms)"); NULL for a run that was judged. `verdict` keeps what
-- the criteria said, which then counts for nothing: the run's overall verdict is `invalid`.
-- `budget`: the BudgetReport as JSON (the budget, the worst stalls with their times and
-- lengths, how many there were, the breach); NULL for lockstep runs.
-- `host`: the host facts the run ran under (scheduling rights, kernel, governor) as JSON.
--
-- Columns are added, not the table rebuilt: `runs` is the parent of three tables' foreign keys,
-- and the verdict's CHECK needs no new value.
ALTER TABLE runs ADD COLUMN invalid TEXT;
ALTER TABLE runs ADD COLUMN budget TEXT CHECK (budget IS NULL OR json_valid(budget));
ALTER TABLE runs ADD COLUMN host TEXT CHECK (host IS NULL OR json_valid(host));
