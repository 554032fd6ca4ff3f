-- A campaign is either a plan of runs (`runs`: it settles when its last run ends) or a
-- worst-case search (`search`: its runs are created batch by batch by whoever drives it, and
-- only its driver ends it). The driver holds the search under a lease like a run's, so a
-- replica that dies mid-search leaves it to another (which replays the seeded search over the
-- runs already stored). `search_state` is its progress while it runs, then its report.
ALTER TABLE campaigns ADD COLUMN kind TEXT NOT NULL DEFAULT 'runs'
    CHECK (kind IN ('runs', 'search'));
ALTER TABLE campaigns ADD COLUMN search_state TEXT
    CHECK (search_state IS NULL OR json_valid(search_state));
ALTER TABLE campaigns ADD COLUMN driver TEXT;
ALTER TABLE campaigns ADD COLUMN driver_expires_ms INTEGER;
