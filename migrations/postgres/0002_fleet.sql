-- The queue lives in the database (see migrations/sqlite/0006_fleet.sql for the why): leases,
-- attempts, routing and where each run ran; and the rig agents.

ALTER TABLE runs ADD COLUMN lease_owner TEXT;
ALTER TABLE runs ADD COLUMN lease_expires_ms BIGINT;
ALTER TABLE runs ADD COLUMN attempts BIGINT NOT NULL DEFAULT 0;
ALTER TABLE runs ADD COLUMN rig TEXT;
ALTER TABLE runs ADD COLUMN requires TEXT NOT NULL DEFAULT '[]' CHECK (requires::jsonb IS NOT NULL);
ALTER TABLE runs ADD COLUMN device TEXT;
ALTER TABLE runs ADD COLUMN exclusive BOOLEAN NOT NULL DEFAULT FALSE;
ALTER TABLE runs ADD COLUMN lockstep BOOLEAN NOT NULL DEFAULT TRUE;

UPDATE runs SET
    lockstep = (coalesce(run_spec::jsonb #>> '{timing,mode}', 'lockstep') = 'lockstep'),
    exclusive = (coalesce(run_spec::jsonb #>> '{timing,mode}', 'lockstep') <> 'lockstep'
                 OR link LIKE 'serial:%');

CREATE INDEX runs_queue ON runs (status, campaign_id, ordinal);

CREATE TABLE agents (
    name          TEXT    PRIMARY KEY,
    tags          TEXT    NOT NULL DEFAULT '[]' CHECK (tags::jsonb IS NOT NULL),
    devices       TEXT    NOT NULL DEFAULT '[]' CHECK (devices::jsonb IS NOT NULL),
    links         TEXT    NOT NULL DEFAULT '[]' CHECK (links::jsonb IS NOT NULL),
    firmwares     TEXT    NOT NULL DEFAULT '[]' CHECK (firmwares::jsonb IS NOT NULL),
    host          TEXT    CHECK (host IS NULL OR host::jsonb IS NOT NULL),
    version       TEXT    NOT NULL,
    registered_at TEXT    NOT NULL,
    last_seen     TEXT    NOT NULL,
    last_seen_ms  BIGINT  NOT NULL
);

-- Cancel asked for: no queued run of the campaign starts; it ends cancelled once its runs in
-- progress have finished.
ALTER TABLE campaigns ADD COLUMN cancelled_at TEXT;
