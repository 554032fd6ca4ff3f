-- Series chunks may also be stored as (server/src/store/codec/mod.rs):
--   'f64le+xor+shuffle+zstd'   the 8 byte planes of 'f64le+xor+shuffle+zrle' (each value's bits
--                              XOR the previous value's, octets transposed) as one zstd frame
--                              (RFC 8878, content size in the frame header, no checksum);
--   'f64le+delta2+shuffle+zstd'
--                              the same container, but each value's bit pattern as u64 minus
--                              2 a - b (wrapping, over the two patterns before; the previous one
--                              for the second sample, 0 for the first), zigzag coded: the
--                              integer-domain second difference (smooth signals);
--   'f64le+scaled+delta+shuffle+zstd'
--                              every value is q / scale for an integer q (checked bit for bit at
--                              encoding): the scale as f64 LE, then one zstd frame of the byte
--                              planes of q's first differences, zigzag coded, as u64 LE (the
--                              DUT's telemetry in wire units: mV, mN, urad).
-- What the store writes from this migration on: about 4x less CPU than the zero-run + deflate
-- planes of 0002 both ways, at the same size. Every older encoding still decodes.
--
-- As in 0002, the CHECK constraint can only widen by rebuilding the table; rows are copied as
-- they are (nothing is re-encoded).

CREATE TABLE series_chunks_new (
    run_id       INTEGER NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
    channel      TEXT    NOT NULL,
    chunk_index  INTEGER NOT NULL,
    first_sample INTEGER NOT NULL,
    n_samples    INTEGER NOT NULL CHECK (n_samples > 0),
    t_first      REAL    NOT NULL,
    t_last       REAL    NOT NULL,
    encoding     TEXT    NOT NULL
                 CHECK (encoding IN ('f64le', 'f64le+deflate', 'f64le+xor+shuffle+deflate',
                                     'f64le+xor+shuffle+zrle', 'f64le+xor2+shuffle+zrle',
                                     'f64le+xor+shuffle+zstd', 'f64le+delta2+shuffle+zstd',
                                     'f64le+scaled+delta+shuffle+zstd')),
    data         BLOB    NOT NULL,
    PRIMARY KEY (run_id, channel, chunk_index)
);

INSERT INTO series_chunks_new (run_id, channel, chunk_index, first_sample, n_samples, t_first,
                               t_last, encoding, data)
    SELECT run_id, channel, chunk_index, first_sample, n_samples, t_first, t_last, encoding, data
    FROM series_chunks;

DROP TABLE series_chunks;
ALTER TABLE series_chunks_new RENAME TO series_chunks;
CREATE INDEX series_chunks_window ON series_chunks (run_id, channel, t_last, t_first);
