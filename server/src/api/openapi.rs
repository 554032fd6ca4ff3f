//! `GET /api/openapi.json` (utoipa, from the handlers' own annotations, collected by the same
//! list that serves them: [`super::api_routes`]) and Swagger UI at `/api/docs`, served from
//! files vendored into the binary (no download at build or run time).

use super::AppState;
use axum::Router;
use serde::Serialize;
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::{Modify, OpenApi, ToSchema};
use utoipa_swagger_ui::SwaggerUi;

/// Every error: `{"error": {"code", "message", "field"?}}`.
#[derive(Debug, Serialize, ToSchema)]
pub struct ErrorBody {
    pub error: ErrorDetail,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct ErrorDetail {
    /// Machine-readable kind: invalid, not_found, conflict, unauthorized, shutting_down, store, ...
    pub code: String,
    /// What was wrong, for a person.
    pub message: String,
    /// The request field at fault (`scenarios[0].duration_s`, `link`, `id`, ...), when one is.
    pub field: Option<String>,
}

/// `202 Accepted` of a campaign.
#[derive(Debug, Serialize, ToSchema)]
pub struct Created {
    pub id: i64,
    /// `/api/campaigns/{id}`
    pub location: String,
}

#[derive(Debug, Serialize, ToSchema)]
pub struct Health {
    /// `ok`
    pub status: String,
    pub version: String,
    /// The host's real-time check at start (`wiprig check-host`'s bare timer): `status` is
    /// `off`, `checking`, `failed` (with `error`) or `done`, with the report: `facts`
    /// (scheduling rights, kernel, isolation, governor), per-rate `rates` figures, the
    /// `budget` they were held to and the `verdict` (highest rate held).
    #[schema(value_type = Object)]
    pub host: serde_json::Value,
    pub auth: HealthAuth,
}

/// What `/api/health` says of the server's authentication (never a credential).
#[derive(Debug, Serialize, ToSchema)]
pub struct HealthAuth {
    /// Whether requests that change something need `Authorization: Bearer <token>`.
    pub token_required: bool,
}

/// Declares the bearer scheme the mutating endpoints name.
struct BearerAuth;

impl Modify for BearerAuth {
    fn modify(&self, openapi: &mut utoipa::openapi::OpenApi) {
        let components = openapi.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "bearer",
            SecurityScheme::Http(HttpBuilder::new().scheme(HttpAuthScheme::Bearer).build()),
        );
    }
}

/// The document's info, shared schemas, bearer scheme and tags; [`super::api_routes`] adds the
/// paths.
#[derive(OpenApi)]
#[openapi(
    info(
        title = "wiprig",
        description = "Hardware-in-the-loop rig for a wheeled inverted pendulum controller: campaigns, runs, series, live telemetry, comparisons. Mutating requests need `Authorization: Bearer <token>` when the server has a token configured.",
    ),
    // The API's paths come from `api_routes`; this one is served by Swagger UI's router.
    paths(openapi_json),
    components(schemas(ErrorBody, ErrorDetail, Created, Health, HealthAuth)),
    modifiers(&BearerAuth),
    tags(
        (name = "server"), (name = "model"), (name = "metrics"), (name = "campaigns"), (name = "runs"), (name = "compare"),
    ),
)]
pub struct ApiDoc;

/// The document served at `/api/openapi.json`: [`ApiDoc`] with every route's operation.
pub fn document() -> utoipa::openapi::OpenApi {
    super::api_routes().into_openapi()
}

/// Declared only for the document (the route itself is Swagger UI's).
#[utoipa::path(get, path = "/api/openapi.json", tag = "server",
    responses((status = 200, description = "This OpenAPI document", body = Object)))]
#[allow(dead_code)]
fn openapi_json() {}

/// Swagger UI at `/api/docs` and the document at `/api/openapi.json` (mounted at the top level:
/// Swagger UI registers the paths as given).
pub fn router() -> Router<AppState> {
    Router::new().merge(SwaggerUi::new("/api/docs").url("/api/openapi.json", document()))
}
