//! `GET /api/links`: the rig's link table ([`crate::rig::link::LINKS`]), what each kind of link
//! can do, and the serial devices this server's allowlist offers (by name, never by path), so
//! the dashboard's link choice and a script's come from the server that opens the links.

use super::AppState;
use crate::rig::link::{FirmwareChoice, LINKS, LinkCapabilities};
use axum::Json;
use axum::extract::State;
use serde::Serialize;
use utoipa::ToSchema;

/// One kind of link.
#[derive(Debug, Serialize, ToSchema)]
pub(super) struct LinkInfo {
    /// As a spec or a request writes it (`serial` takes `serial:NAME[@BAUD]`).
    name: &'static str,
    summary: &'static str,
    /// The DUT runs on the rig's simulated clock: deterministic, lockstep as fast as it goes.
    simulated: bool,
    /// Byte corruption can be injected (the link carries octets).
    carries_bytes: bool,
    /// A run needs the rig to itself: one at a time.
    exclusive: bool,
    /// Which firmware a run may choose: `built_in` (the Rust firmware only), `process` (any
    /// build the rig starts as a process), `board` (the board runs what it has).
    #[schema(value_type = String)]
    firmware: FirmwareChoice,
    /// The loop's frames must fit the line rate (checked when a campaign is submitted).
    line_budget: bool,
    /// For `serial`: the allowlisted devices by name; empty for the others.
    devices: Vec<String>,
}

impl LinkInfo {
    fn of(c: &LinkCapabilities, devices: &[String]) -> Self {
        LinkInfo {
            name: c.name,
            summary: c.summary,
            simulated: c.simulated,
            carries_bytes: c.carries_bytes,
            exclusive: c.exclusive,
            firmware: c.firmware,
            line_budget: c.line_budget,
            devices: if c.line_budget {
                devices.to_vec()
            } else {
                Vec::new()
            },
        }
    }
}

#[utoipa::path(get, path = "/api/links", tag = "campaigns", operation_id = "list_links",
    responses((status = 200, description = "Every kind of link, what it can do, and the serial devices of this server's allowlist", body = [LinkInfo])))]
pub(super) async fn list(State(state): State<AppState>) -> Json<Vec<LinkInfo>> {
    let devices: Vec<String> = state.config.serial.iter().map(|d| d.name.clone()).collect();
    Json(LINKS.iter().map(|c| LinkInfo::of(c, &devices)).collect())
}
