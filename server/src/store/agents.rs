//! Rig agents as the fleet knows them: what each registered (tags, serial devices, links,
//! firmware builds, host report) and when it was last heard from. An agent is only ever handed
//! work when it asks for it, so an agent that went silent is shown offline but never holds a
//! run it cannot carry out (its leases lapse instead).

use super::sql::NOW_MS;
use super::*;

/// What an agent says about itself when it registers.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AgentInfo {
    pub name: String,
    pub tags: Vec<String>,
    /// Serial devices of its own allowlist, by name.
    pub devices: Vec<String>,
    pub links: Vec<String>,
    pub firmwares: Vec<String>,
    /// Its `check-host` report, if it ran one.
    pub host: Option<Value>,
    pub version: String,
}

/// An agent as listed.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct AgentRow {
    #[serde(flatten)]
    pub info: AgentInfo,
    pub registered_at: String,
    pub last_seen: String,
    /// Milliseconds since it was last heard from, by the database's clock.
    pub silent_ms: i64,
    /// The run it holds, if any.
    pub run: Option<RunId>,
}

#[derive(sqlx::FromRow)]
struct AgentRaw {
    name: String,
    tags: String,
    devices: String,
    links: String,
    firmwares: String,
    host: Option<String>,
    version: String,
    registered_at: String,
    last_seen: String,
    silent_ms: i64,
    run: Option<i64>,
}

impl Store {
    /// Records (or updates) an agent's registration.
    pub async fn register_agent(&self, agent: &AgentInfo) -> Result<(), StoreError> {
        let host = agent.host.as_ref().map(serde_json::to_string).transpose()?;
        on_pool!(self, writer, |pool| {
            sqlx::query(sqlf!(
                self,
                "INSERT INTO agents (name, tags, devices, links, firmwares, host, version, \
                   registered_at, last_seen, last_seen_ms) \
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, {NOW}, {NOW}, {NOW_MS}) \
                 ON CONFLICT (name) DO UPDATE SET tags = excluded.tags, \
                   devices = excluded.devices, links = excluded.links, \
                   firmwares = excluded.firmwares, host = excluded.host, \
                   version = excluded.version, registered_at = excluded.registered_at, \
                   last_seen = excluded.last_seen, last_seen_ms = excluded.last_seen_ms"
            ))
            .bind(&agent.name)
            .bind(serde_json::to_string(&agent.tags)?)
            .bind(serde_json::to_string(&agent.devices)?)
            .bind(serde_json::to_string(&agent.links)?)
            .bind(serde_json::to_string(&agent.firmwares)?)
            .bind(host)
            .bind(&agent.version)
            .execute(pool)
            .await?;
        });
        Ok(())
    }

    /// Notes that agent `name` was heard from; false if it never registered.
    pub async fn touch_agent(&self, name: &str) -> Result<bool, StoreError> {
        let done = on_pool!(self, writer, |pool| {
            sqlx::query(sqlf!(
                self,
                "UPDATE agents SET last_seen = {NOW}, last_seen_ms = {NOW_MS} WHERE name = ?1"
            ))
            .bind(name)
            .execute(pool)
            .await?
            .rows_affected()
        });
        Ok(done == 1)
    }

    /// Every registered agent, by name, with the run it holds.
    pub async fn list_agents(&self) -> Result<Vec<AgentRow>, StoreError> {
        let raws: Vec<AgentRaw> = on_pool!(self, reader, |pool| {
            sqlx::query_as(sqlf!(
                self,
                "SELECT a.name, a.tags, a.devices, a.links, a.firmwares, a.host, a.version, \
                   a.registered_at, a.last_seen, {NOW_MS} - a.last_seen_ms AS silent_ms, \
                   (SELECT max(r.id) FROM runs r WHERE r.status = 'running' \
                      AND substr(r.lease_owner, 1, length(a.name) + 7) = 'agent:' || a.name || ':') \
                   AS run \
                 FROM agents a ORDER BY a.name"
            ))
            .fetch_all(pool)
            .await?
        });
        raws.into_iter()
            .map(|r| {
                Ok(AgentRow {
                    info: AgentInfo {
                        name: r.name,
                        tags: serde_json::from_str(&r.tags)?,
                        devices: serde_json::from_str(&r.devices)?,
                        links: serde_json::from_str(&r.links)?,
                        firmwares: serde_json::from_str(&r.firmwares)?,
                        host: json_opt(r.host)?,
                        version: r.version,
                    },
                    registered_at: r.registered_at,
                    last_seen: r.last_seen,
                    silent_ms: r.silent_ms,
                    run: r.run,
                })
            })
            .collect()
    }
}
