-- Series chunks may also be stored as (server/src/store/codec.rs):
--   'f64le+xor+shuffle+zrle'   the XOR + byte-transpose of 'f64le+xor+shuffle+deflate', with
--                              runs of zero octets replaced by counts instead of deflate (token
--                              0x00..0x7F: that many + 1 literal octets follow; 0x80..0xFE:
--                              (token - 0x7F) zero octets; 0xFF: zero octets, count as unsigned
--                              LEB128);
--   'f64le+xor2+shuffle+zrle'  the same, but each value XORs its linear extrapolation
--                              2 x[k-1] - x[k-2] (the previous value for the second sample and
--                              where the extrapolation or its inputs are not finite; 0 for the
--                              first): smooth signals leave two to three more zero planes.
-- Container of both: for each of the 8 planes, a mode octet (0 zero-run tokens as above, 1 raw
-- deflate), the plane's data length as u32 LE, the data. Deflate only for planes with structure
-- besides zero runs (sensor noise in the mid mantissa octets); a fraction of deflate's CPU.
--
-- SQLite cannot change a CHECK constraint in place: the table is rebuilt with the wider list and
-- the rows copied as they are (nothing is re-encoded; every older encoding still decodes).
-- Nothing references series_chunks, so dropping the old table touches no other row.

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
                                     'f64le+xor+shuffle+zrle', 'f64le+xor2+shuffle+zrle')),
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
