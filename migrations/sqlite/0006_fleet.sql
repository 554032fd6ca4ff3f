-- The queue lives in the database: a run is claimed by a worker (a local worker of a server
-- or a rig agent) under a lease its holder renews; an expired lease puts a lockstep run back
-- in the queue (attempts counted) and ends a real-time or serial run as interrupted. Each run
-- also records how it may be routed (tags, serial device, whether it needs a rig to itself)
-- and where it ran (`rig`: an agent's name, or `local`).

ALTER TABLE runs ADD COLUMN lease_owner TEXT;
ALTER TABLE runs ADD COLUMN lease_expires_ms INTEGER;
ALTER TABLE runs ADD COLUMN attempts INTEGER NOT NULL DEFAULT 0;
ALTER TABLE runs ADD COLUMN rig TEXT;
ALTER TABLE runs ADD COLUMN requires TEXT NOT NULL DEFAULT '[]' CHECK (json_valid(requires));
ALTER TABLE runs ADD COLUMN device TEXT;
ALTER TABLE runs ADD COLUMN exclusive BOOLEAN NOT NULL DEFAULT 0;
ALTER TABLE runs ADD COLUMN lockstep BOOLEAN NOT NULL DEFAULT 1;

-- Runs stored before this migration: what their spec says.
UPDATE runs SET
    lockstep = (coalesce(json_extract(run_spec, '$.timing.mode'), 'lockstep') = 'lockstep'),
    exclusive = (coalesce(json_extract(run_spec, '$.timing.mode'), 'lockstep') <> 'lockstep'
                 OR link LIKE 'serial:%');

CREATE INDEX runs_queue ON runs (status, campaign_id, ordinal);

CREATE TABLE agents (
    name          TEXT    PRIMARY KEY,
    tags          TEXT    NOT NULL DEFAULT '[]' CHECK (json_valid(tags)),
    devices       TEXT    NOT NULL DEFAULT '[]' CHECK (json_valid(devices)),
    links         TEXT    NOT NULL DEFAULT '[]' CHECK (json_valid(links)),
    firmwares     TEXT    NOT NULL DEFAULT '[]' CHECK (json_valid(firmwares)),
    host          TEXT    CHECK (host IS NULL OR json_valid(host)),
    version       TEXT    NOT NULL,
    registered_at TEXT    NOT NULL,
    last_seen     TEXT    NOT NULL,
    last_seen_ms  INTEGER NOT NULL
);

-- Cancel asked for: no queued run of the campaign starts; it ends cancelled once its runs in
-- progress have finished.
ALTER TABLE campaigns ADD COLUMN cancelled_at TEXT;
