-- wiprig campaign store, first schema.
--
-- One SQLite file holds every campaign a rig ran, for good: what was asked (the spec), what
-- each run produced (summary rows a list or a compare can filter on, JSON documents the API
-- returns as they are) and the full-rate time series as BLOB chunks. Timestamps are RFC 3339
-- UTC text (sortable as text, readable in the sqlite3 shell). JSON columns hold the serde form
-- of the rig engine's types (server/src/rig), so the store never re-models them.

-- A campaign: one submitted spec (a preset or a file), expanded into runs by its sweep.
CREATE TABLE campaigns (
    id          INTEGER PRIMARY KEY,
    -- The spec's own name, denormalised for listing without parsing `spec`.
    name        TEXT    NOT NULL,
    -- The built-in preset it came from (`paper-b`), NULL for a hand-written spec; filterable.
    preset      TEXT,
    -- The whole CampaignSpec as JSON, exactly as it was run (rerun = submit it again).
    spec        TEXT    NOT NULL CHECK (json_valid(spec)),
    -- The campaign seed (also inside `spec`); a column so it shows in lists. SQLite integers are
    -- signed 64-bit: the u64 is stored by its bit pattern.
    seed        INTEGER NOT NULL,
    -- Lifecycle: queued -> running -> completed | cancelled | failed.
    status      TEXT    NOT NULL DEFAULT 'queued'
                CHECK (status IN ('queued', 'running', 'completed', 'cancelled', 'failed')),
    created_at  TEXT    NOT NULL,
    started_at  TEXT,
    finished_at TEXT,
    -- Why the campaign failed or was cancelled ("interrupted" after a crash); NULL otherwise.
    error       TEXT
);

-- `GET /campaigns?status=..` pages newest first.
CREATE INDEX campaigns_status_created ON campaigns (status, created_at DESC, id DESC);
CREATE INDEX campaigns_created ON campaigns (created_at DESC, id DESC);
CREATE INDEX campaigns_preset ON campaigns (preset, created_at DESC);

-- A run: one scenario at one sweep point on one DUT. Created `queued` when the campaign is
-- planned, so progress is (finished runs / all runs) and a crash leaves a visible trace.
CREATE TABLE runs (
    id              INTEGER PRIMARY KEY,
    campaign_id     INTEGER NOT NULL REFERENCES campaigns (id) ON DELETE CASCADE,
    -- Position in the campaign's plan (sweep::plan order), unique within the campaign.
    ordinal         INTEGER NOT NULL,
    -- `push[push_scale=0.5]`: the scenario name plus its sweep point.
    label           TEXT    NOT NULL,
    -- The sweep point as a JSON array of [name, value] pairs ([] without a sweep).
    sweep_values    TEXT    NOT NULL DEFAULT '[]' CHECK (json_valid(sweep_values)),
    -- queued -> running -> completed | link_lost (data up to the loss kept) | error (no data:
    -- the run could not be carried out) | interrupted (the server died mid-run; data so far kept)
    -- | cancelled (its campaign was cancelled before it started).
    status          TEXT    NOT NULL DEFAULT 'queued'
                    CHECK (status IN ('queued', 'running', 'completed', 'interrupted', 'link_lost', 'error', 'cancelled')),
    -- All criteria passed or not; NULL until the run finished with a result.
    verdict         TEXT    CHECK (verdict IN ('pass', 'fail')),
    -- RunEnd as JSON ({"status": "completed"} or {"status": "link_lost", "at_s", "message"}).
    "end"           TEXT    CHECK ("end" IS NULL OR json_valid("end")),
    -- The exact single-run CampaignSpec (sweep applied, one scenario) and seed: replaying it
    -- reproduces the run bit for bit in lockstep.
    run_spec        TEXT    NOT NULL CHECK (json_valid(run_spec)),
    seed            INTEGER NOT NULL,
    -- Link kind as written in a spec (`in-process`, `serial:/dev/ttyUSB0@460800`, ...).
    link            TEXT    NOT NULL,
    -- The DUT as it introduced itself in its HelloAck: compare runs across firmware builds.
    firmware_name   TEXT,
    firmware_version TEXT,
    firmware_capabilities INTEGER,
    protocol_version INTEGER,
    -- RunMetrics, TimingMetrics, RealtimeSetup and the fault log as JSON, for the API to return
    -- whole (steps, histograms); scalar metrics are also in run_metrics for SQL filtering.
    metrics         TEXT    CHECK (metrics IS NULL OR json_valid(metrics)),
    timing          TEXT    CHECK (timing IS NULL OR json_valid(timing)),
    realtime        TEXT    CHECK (realtime IS NULL OR json_valid(realtime)),
    faults          TEXT    CHECK (faults IS NULL OR json_valid(faults)),
    -- Why the run errored (RigError text); NULL otherwise.
    error           TEXT,
    started_at      TEXT,
    finished_at     TEXT,
    UNIQUE (campaign_id, ordinal)
);

-- Listing a campaign's runs in plan order is served by the UNIQUE index above; recovery scans
-- by status.
CREATE INDEX runs_status ON runs (status);
CREATE INDEX runs_firmware ON runs (firmware_name, firmware_version);

-- One row per scalar metric (RunMetrics::NAMES and TimingMetrics::NAMES, bools as 0/1) so that
-- compare and filters are plain SQL. A metric that was not measured has no row.
CREATE TABLE run_metrics (
    run_id  INTEGER NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
    name    TEXT    NOT NULL,
    value   REAL    NOT NULL,
    PRIMARY KEY (run_id, name)
) WITHOUT ROWID;

CREATE INDEX run_metrics_name ON run_metrics (name, value);

-- The criteria verdicts of a run, in the spec's order (idx), one row each.
CREATE TABLE verdicts (
    run_id  INTEGER NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
    idx     INTEGER NOT NULL,
    metric  TEXT    NOT NULL,
    -- One of < <= > >= ==.
    op      TEXT    NOT NULL CHECK (op IN ('<', '<=', '>', '>=', '==')),
    "limit" REAL    NOT NULL,
    -- The measured value; NULL when it was not measured (then passed = 0).
    value   REAL,
    passed  INTEGER NOT NULL CHECK (passed IN (0, 1)),
    -- The criterion's time window as JSON ({"from_s", "to_s"}); NULL for the whole run.
    "window" TEXT   CHECK ("window" IS NULL OR json_valid("window")),
    message TEXT    NOT NULL,
    PRIMARY KEY (run_id, idx)
) WITHOUT ROWID;

-- The full-rate, lossless time series: each channel (series::CHANNELS, `t` included) cut into
-- chunks of consecutive samples, so a windowed read touches only the chunks it needs and no
-- BLOB grows past a few hundred kB.
CREATE TABLE series_chunks (
    run_id       INTEGER NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
    channel      TEXT    NOT NULL,
    chunk_index  INTEGER NOT NULL,
    -- Index of the chunk's first sample in the run, and how many samples it holds: the sample
    -- range is known without decoding, and the t chunks map a time window to sample ranges.
    first_sample INTEGER NOT NULL,
    n_samples    INTEGER NOT NULL CHECK (n_samples > 0),
    -- The `t` of the chunk's first and last sample (t rises monotonically): a time-window read
    -- picks the overlapping chunks in SQL, without decoding anything.
    t_first      REAL    NOT NULL,
    t_last       REAL    NOT NULL,
    -- How `data` decodes to n_samples f64 values:
    --   'f64le'                raw IEEE 754 little-endian, 8 bytes per sample;
    --   'f64le+deflate'        the same, deflate-compressed;
    --   'f64le+xor+shuffle+deflate'  each value's bits XOR the previous value's (the first as
    --                          is), bytes transposed (all byte 0s, then all byte 1s, ...), then
    --                          deflate: smooth signals give long zero runs; still lossless.
    encoding     TEXT    NOT NULL
                 CHECK (encoding IN ('f64le', 'f64le+deflate', 'f64le+xor+shuffle+deflate')),
    data         BLOB    NOT NULL,
    PRIMARY KEY (run_id, channel, chunk_index)
);
-- (A rowid table on purpose: SQLite advises against WITHOUT ROWID for rows of many kB.)

CREATE INDEX series_chunks_window ON series_chunks (run_id, channel, t_last, t_first);
