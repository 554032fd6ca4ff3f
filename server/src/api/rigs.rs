//! `GET /api/rigs`: the fleet as the queue sees it (each agent's tags, devices, state and last
//! heartbeat, and this server's own workers), and why a campaign's queued runs wait when no
//! rig that could take them is online.

use super::{ApiError, AppState};
use crate::rig::link::LinkKind;
use crate::store::{AgentRow, RunRow, RunStatus, rig_may_take};
use axum::Json;
use axum::extract::State;
use serde_json::{Value, json};

/// An agent as listed: `idle`, `running` (with its run) or `offline` (silent for longer than
/// `fleet.offline_after_s`, since its last heartbeat).
fn listed(agent: &AgentRow, offline_after_ms: i64) -> Value {
    let offline = agent.silent_ms > offline_after_ms;
    let state = match (offline, agent.run) {
        (true, _) => "offline",
        (false, Some(_)) => "running",
        (false, None) => "idle",
    };
    let mut v = serde_json::to_value(agent).unwrap_or_default();
    v["state"] = state.into();
    v["offline_since"] = if offline {
        json!(agent.last_seen)
    } else {
        Value::Null
    };
    v
}

#[utoipa::path(get, path = "/api/rigs", tag = "rigs",
    responses((status = 200, description = "Every registered rig agent (name, tags, devices, links, firmwares, host report, state: idle, running with its run, or offline since its last heartbeat) and this server's own workers", body = Object)))]
pub(super) async fn list(State(state): State<AppState>) -> Result<Json<Value>, ApiError> {
    let offline_after = offline_after_ms(&state);
    let rigs: Vec<Value> = state
        .store
        .list_agents()
        .await?
        .iter()
        .map(|a| listed(a, offline_after))
        .collect();
    Ok(Json(json!({
        "rigs": rigs,
        "local": {"rig": "local", "workers": state.runner.workers()},
    })))
}

fn offline_after_ms(state: &AppState) -> i64 {
    (state.config.fleet.offline_after_s * 1000.0) as i64
}

/// The serial device a run's link names, if it is a serial link (`serial:NAME@BAUD`), read with
/// the link's own parser.
fn device_of(link: &str) -> Option<String> {
    match link.parse::<LinkKind>() {
        Ok(LinkKind::Serial { path, .. }) => Some(path),
        _ => None,
    }
}

/// Why queued runs wait: for each distinct need (tags, device) no online rig meets, one
/// sentence naming the first run that has it.
pub(super) async fn waiting_reasons(
    state: &AppState,
    runs: &[RunRow],
) -> Result<Vec<String>, ApiError> {
    let queued: Vec<&RunRow> = runs
        .iter()
        .filter(|r| r.status == RunStatus::Queued)
        .collect();
    if queued.is_empty() {
        return Ok(Vec::new());
    }
    let offline_after = offline_after_ms(state);
    let agents = state.store.list_agents().await?;
    let online: Vec<&AgentRow> = agents
        .iter()
        .filter(|a| a.silent_ms <= offline_after)
        .collect();
    let local = state.runner.config();
    let mut reasons: Vec<(Vec<String>, Option<String>, String)> = Vec::new();
    for run in queued {
        let requires: Vec<String> =
            serde_json::from_value(run.requires.clone()).unwrap_or_default();
        let device = device_of(&run.link);
        // A server's own workers have no tags.
        let locally = local.workers > 0
            && rig_may_take(&[], &local.device_names, &requires, device.as_deref());
        let by_agent = online
            .iter()
            .any(|a| rig_may_take(&a.info.tags, &a.info.devices, &requires, device.as_deref()));
        if locally
            || by_agent
            || reasons
                .iter()
                .any(|(t, d, _)| *t == requires && *d == device)
        {
            continue;
        }
        let need = match (&requires[..], &device) {
            ([], Some(d)) => format!("the rig that has serial device `{d}`"),
            (tags @ [_, ..], None) => format!("a rig with tags [{}]", tags.join(", ")),
            (tags, Some(d)) => format!(
                "a rig with tags [{}] and serial device `{d}`",
                tags.join(", ")
            ),
            (_, None) => "a rig: this server runs nothing itself (workers = 0)".into(),
        };
        let sentence = format!(
            "run {} ({}) waits for {need}; no rig online has it",
            run.id, run.label
        );
        reasons.push((requires, device, sentence));
    }
    Ok(reasons.into_iter().map(|(_, _, s)| s).collect())
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_serial_link_names_its_device() {
        assert_eq!(
            super::device_of("serial:f2808@460800").as_deref(),
            Some("f2808")
        );
        assert_eq!(super::device_of("pty"), None);
    }
}
