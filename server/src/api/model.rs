//! `GET /api/model`: the linearization of the reference parameter set (what `wiprig model`
//! prints), so a dashboard or CI job can read it without the CLI.

use axum::{Json, http::StatusCode};
use serde_json::{Value, json};
use wiprig_plant_emulator::{Linearization, Params};

pub(crate) fn model_json(params: &Params) -> Option<Value> {
    let lin = Linearization::analytic(params);
    let poles = lin.open_loop_poles()?;
    let c = params.coefficients();
    Some(json!({
        "A": lin.a,
        "B": lin.b,
        "W": lin.w,
        "open_loop_poles": poles,
        "params": params,
        "derived": { "alpha": c.alpha, "beta": c.beta, "E11": c.e11, "E22": c.e22, "E12_0": c.e12_0 },
        "state": ["phi", "phi_dot", "theta", "theta_dot"],
        "input": "V (volts, both motors)",
        "disturbance": "F_d (N at height d, positive toward -x)",
    }))
}

#[utoipa::path(get, path = "/api/model", tag = "model",
    responses((status = 200, description = "A, B, W of the linearization at upright, open-loop poles, parameters", body = Object),
              (status = 422, description = "The eigenvalue iteration did not converge", body = super::openapi::ErrorBody)))]
pub(super) async fn model() -> Result<Json<Value>, (StatusCode, Json<Value>)> {
    model_json(&Params::reference()).map(Json).ok_or_else(|| {
        let body =
            json!({"error": {"code": "numeric", "message": "eigenvalues of A did not converge"}});
        (StatusCode::UNPROCESSABLE_ENTITY, Json(body))
    })
}
