-- Search campaigns (see migrations/sqlite/0008_search.sql).
ALTER TABLE campaigns ADD COLUMN kind TEXT NOT NULL DEFAULT 'runs'
    CHECK (kind IN ('runs', 'search'));
ALTER TABLE campaigns ADD COLUMN search_state TEXT
    CHECK (search_state IS NULL OR search_state::jsonb IS NOT NULL);
ALTER TABLE campaigns ADD COLUMN driver TEXT;
ALTER TABLE campaigns ADD COLUMN driver_expires_ms BIGINT;
