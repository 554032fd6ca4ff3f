//! The store's one SQL text for both backends, and the few places the dialects differ.
//!
//! Every query is written once, in SQLite's syntax with numbered placeholders (`?1`), and with
//! markers for what the dialects spell differently: [`NOW`] (the current time as RFC 3339 UTC
//! text with milliseconds) and [`FIRMWARE_LIST`] (a campaign's distinct firmware builds, comma
//! separated). [`Dialect::translate`] turns it into the backend's text at run time (a scan of
//! a few hundred bytes per query, nothing next to a round trip).

/// The current time as RFC 3339 UTC text with milliseconds (both backends store timestamps as
/// sortable text, so rows read the same from either).
pub(super) const NOW: &str = "\u{1}now\u{1}";

/// `firmware_name || ' ' || firmware_version` of a campaign's runs (`r`), distinct, joined by
/// commas.
pub(super) const FIRMWARE_LIST: &str = "\u{1}firmwares\u{1}";

/// The current time in milliseconds since the Unix epoch, by the database's clock: leases are
/// compared with it, so replicas and agents on hosts whose clocks disagree still agree on
/// which lease has expired.
pub(super) const NOW_MS: &str = "\u{1}now_ms\u{1}";

/// After a `SELECT` of queue rows in a write transaction: PostgreSQL locks the rows it
/// returns and skips rows another transaction holds (`FOR UPDATE SKIP LOCKED`), so concurrent
/// claimers never wait on each other nor take the same run; SQLite needs nothing, its write
/// transaction already excludes every other writer.
pub(super) const FOR_UPDATE: &str = "\u{1}for_update\u{1}";

/// Which SQL a backend speaks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dialect {
    Sqlite,
    Postgres,
}

impl Dialect {
    /// `text` (SQLite syntax with the markers above) as this backend runs it.
    pub(super) fn translate(self, text: &str) -> String {
        let (now, firmwares, now_ms, for_update) = match self {
            Dialect::Sqlite => (
                "strftime('%Y-%m-%dT%H:%M:%fZ', 'now')",
                "group_concat(DISTINCT r.firmware_name || ' ' || r.firmware_version)",
                "CAST((julianday('now') - 2440587.5) * 86400000.0 AS INTEGER)",
                "",
            ),
            Dialect::Postgres => (
                "to_char(clock_timestamp() AT TIME ZONE 'UTC', 'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"')",
                "string_agg(DISTINCT r.firmware_name || ' ' || r.firmware_version, ',')",
                "CAST(floor(extract(epoch FROM clock_timestamp()) * 1000) AS BIGINT)",
                " FOR UPDATE SKIP LOCKED",
            ),
        };
        let text = text
            .replace(NOW, now)
            .replace(FIRMWARE_LIST, firmwares)
            .replace(NOW_MS, now_ms)
            .replace(FOR_UPDATE, for_update);
        match self {
            Dialect::Sqlite => text,
            Dialect::Postgres => numbered_dollars(&text),
        }
    }
}

/// `?N` placeholders as PostgreSQL's `$N` (the store's SQL has no `?` anywhere else).
fn numbered_dollars(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        if c == '?' && chars.peek().is_some_and(char::is_ascii_digit) {
            out.push('$');
        } else {
            out.push(c);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn placeholders_and_markers_become_each_dialects_own() {
        let text = format!("UPDATE runs SET finished_at = {NOW} WHERE id = ?1 AND x = ?12");
        assert_eq!(
            Dialect::Postgres.translate(&text),
            "UPDATE runs SET finished_at = to_char(clock_timestamp() AT TIME ZONE 'UTC', \
             'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"') WHERE id = $1 AND x = $12"
        );
        assert_eq!(
            Dialect::Sqlite.translate(&text),
            "UPDATE runs SET finished_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') WHERE id = ?1 AND x = ?12"
        );
        assert!(
            Dialect::Postgres
                .translate(FIRMWARE_LIST)
                .starts_with("string_agg(DISTINCT")
        );
    }
}
