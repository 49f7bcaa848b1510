//! The `/api` handlers and their OpenAPI description (utoipa): job creation (JSON or multipart),
//! listing with cursor pagination, job state, SSE events, cancel, result files, presets, target
//! preview; plus `/healthz`, `/readyz`, `/metrics`, `/api/openapi.json` and the bearer-token
//! check on writes. Every refusal is problem+json naming the field, and nothing is stored for a
//! refused request: the spec and its target are fully validated before the one INSERT.

use std::collections::{HashMap, VecDeque};
use std::convert::Infallible;
use std::path::{Path as FsPath, PathBuf};
use std::time::Duration;

use axum::body::Bytes;
use axum::extract::{FromRequest, Multipart, Path, Query, Request, State};
use axum::http::{HeaderMap, HeaderValue, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::sse::{Event, KeepAlive, Sse};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use futures_util::Stream;
use jobs::{ArtifactKind, EventKind, JobRecord, JobSpec, JobState, ListQuery, TargetSpec};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityScheme};
use utoipa::{IntoParams, Modify, OpenApi, ToSchema};
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::AppState;
use crate::error::{ApiError, Problem, pattern_error};

/// The OpenAPI document's fixed parts; paths are added by the router.
#[derive(OpenApi)]
#[openapi(
    info(
        title = "ropetrick API",
        description = "Train a nozzle policy that prints a target curve with a coiling viscous thread; \
                       follow the job, download results and G-code. Errors are application/problem+json.",
        version = "1"
    ),
    modifiers(&BearerAuth),
    components(schemas(Problem, JobSpec, JobState))
)]
pub struct ApiDoc;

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

/// The `/api` routes with their OpenAPI paths.
pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::with_openapi(ApiDoc::openapi())
        .routes(routes!(create_job, list_jobs))
        .routes(routes!(get_job))
        .routes(routes!(job_events))
        .routes(routes!(cancel_job))
        .routes(routes!(job_result))
        .routes(routes!(job_gcode))
        .routes(routes!(job_pattern_svg))
        .routes(routes!(job_policy))
        .routes(routes!(add_print, list_prints))
        .routes(routes!(
            crate::studies::create_study,
            crate::studies::list_studies
        ))
        .routes(routes!(crate::studies::get_study))
        .routes(routes!(crate::studies::cancel_study))
        .routes(routes!(list_presets))
        .routes(routes!(preview_target))
        .routes(routes!(healthz))
        .routes(routes!(readyz))
        .routes(routes!(metrics))
}

/// The complete OpenAPI document (also served at `/api/openapi.json`).
pub fn openapi() -> utoipa::openapi::OpenApi {
    let (_, mut doc) = router().split_for_parts();
    doc.paths.paths.insert(
        "/api/openapi.json".to_string(),
        utoipa::openapi::PathItem::new(
            utoipa::openapi::HttpMethod::Get,
            utoipa::openapi::path::OperationBuilder::new()
                .operation_id(Some("openapi"))
                .summary(Some("This OpenAPI document"))
                .response(
                    "200",
                    utoipa::openapi::ResponseBuilder::new()
                        .description("OpenAPI 3.1 document")
                        .content(
                            "application/json",
                            utoipa::openapi::ContentBuilder::new()
                                .schema(Some(
                                    utoipa::openapi::ObjectBuilder::new()
                                        .schema_type(utoipa::openapi::schema::Type::Object),
                                ))
                                .build(),
                        ),
                ),
        ),
    );
    doc
}

/// Routes outside the OpenAPI router's own description (the document itself).
pub fn service_routes() -> Router<AppState> {
    Router::new().route("/api/openapi.json", get(openapi_json))
}

async fn openapi_json() -> Response {
    static DOC: std::sync::OnceLock<String> = std::sync::OnceLock::new();
    let body = DOC.get_or_init(|| openapi().to_json().unwrap_or_else(|_| "{}".into()));
    ([(header::CONTENT_TYPE, "application/json")], body.clone()).into_response()
}

// ---------------------------------------------------------------------------------------------
// Auth

/// Middleware: with a token configured, every request but GET/HEAD/OPTIONS needs
/// `Authorization: Bearer <token>`.
pub async fn require_token(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let Some(token) = state.api_token.as_deref() else {
        return next.run(req).await;
    };
    if matches!(*req.method(), Method::GET | Method::HEAD | Method::OPTIONS) {
        return next.run(req).await;
    }
    let given = req
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer "))
        .map(str::trim);
    match given {
        Some(g) if constant_time_eq(g.as_bytes(), token.as_bytes()) => next.run(req).await,
        Some(_) => unauthorized("the bearer token is wrong"),
        None => unauthorized("this server needs `Authorization: Bearer <token>` on writes"),
    }
}

fn unauthorized(detail: &str) -> Response {
    ApiError::new(
        StatusCode::UNAUTHORIZED,
        "unauthorized",
        "Missing or wrong API token",
        detail,
    )
    .with_field("Authorization")
    .into_response()
}

/// Compares without an early exit, so response time does not reveal the matching prefix.
fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    if a.len() != b.len() {
        return false;
    }
    a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

// ---------------------------------------------------------------------------------------------
// Schemas

/// A job as the API shows it.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct JobOut {
    /// Job id.
    pub id: i64,
    /// queued | running | succeeded | failed | cancelled.
    pub state: JobState,
    /// The normalised spec (every default explicit).
    #[schema(value_type = JobSpec)]
    pub spec: Value,
    /// Higher runs first.
    pub priority: i64,
    /// Attempts so far.
    pub attempts: u32,
    /// Attempts allowed.
    pub max_attempts: u32,
    /// A cancel was requested while it ran.
    pub cancel_requested: bool,
    /// Latest progress, once the worker reported any.
    pub progress: Option<jobs::ProgressSummary>,
    /// Why it failed, or why an attempt was lost.
    pub error: Option<String>,
    /// RFC 3339 UTC.
    pub created_at: String,
    /// RFC 3339 UTC, first claim.
    pub started_at: Option<String>,
    /// RFC 3339 UTC, terminal state reached.
    pub finished_at: Option<String>,
    /// The study the job belongs to (`/api/studies/{id}`), or null.
    pub study_id: Option<i64>,
    /// Related resources.
    pub links: JobLinks,
}

/// URLs of a job's resources.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct JobLinks {
    /// This job.
    #[serde(rename = "self")]
    pub self_: String,
    /// SSE progress and state events.
    pub events: String,
    /// Result JSON (when succeeded).
    pub result: String,
    /// G-code (when succeeded).
    pub gcode: String,
    /// Deposited pattern as SVG (when succeeded).
    pub pattern_svg: String,
    /// Policy checkpoint (tar).
    pub policy: String,
}

impl From<JobRecord> for JobOut {
    fn from(r: JobRecord) -> Self {
        let base = format!("/api/jobs/{}", r.id);
        JobOut {
            id: r.id,
            state: r.state,
            spec: r.spec,
            priority: r.priority,
            attempts: r.attempts,
            max_attempts: r.max_attempts,
            cancel_requested: r.cancel_requested,
            progress: r.progress,
            error: r.error,
            created_at: r.created_at,
            started_at: r.started_at,
            finished_at: r.finished_at,
            study_id: r.study_id,
            links: JobLinks {
                events: format!("{base}/events"),
                result: format!("{base}/result"),
                gcode: format!("{base}/gcode"),
                pattern_svg: format!("{base}/pattern.svg"),
                policy: format!("{base}/policy"),
                self_: base,
            },
        }
    }
}

/// One page of jobs, newest first.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct JobPage {
    /// The jobs.
    pub items: Vec<JobOut>,
    /// URL of the next page, or null on the last page.
    pub next: Option<String>,
}

/// The multipart form of `POST /api/jobs`.
#[derive(ToSchema)]
#[allow(dead_code)] // documentation only: the handler reads the parts itself
pub struct JobForm {
    /// The target file: SVG or CSV (header x_m,y_m or x_mm,y_mm).
    #[schema(value_type = String, format = Binary)]
    target: Vec<u8>,
    /// The job spec as JSON, without `target` (it comes from the file).
    #[schema(value_type = Option<String>)]
    spec: Option<String>,
}

/// Body of `POST /api/targets/preview`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PreviewRequest {
    /// The target.
    #[schema(schema_with = jobs::openapi::target_schema)]
    pub target: TargetSpec,
    /// Scaling.
    #[serde(default)]
    pub fit: jobs::FitSpec,
    /// The job spec's simulator configuration. Given this, `fluid` or `nozzle`, the answer
    /// carries printability advice for that set-up (the fields' defaults fill the rest).
    #[serde(default)]
    pub configuration: Option<jobs::Configuration>,
    /// The job spec's fluid overrides (see `configuration`).
    #[serde(default)]
    pub fluid: Option<jobs::FluidSpec>,
    /// The job spec's nozzle (height, speed bound; see `configuration`).
    #[serde(default)]
    pub nozzle: Option<jobs::NozzleSpec>,
}

/// The set-up printability advice is given for: the job spec's `configuration`, `fluid` and
/// `nozzle` (the multipart preview's `spec` part).
#[derive(Debug, Default, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AdviceSetup {
    /// See the job spec.
    #[serde(default)]
    pub configuration: Option<jobs::Configuration>,
    /// See the job spec.
    #[serde(default)]
    pub fluid: Option<jobs::FluidSpec>,
    /// See the job spec.
    #[serde(default)]
    pub nozzle: Option<jobs::NozzleSpec>,
}

impl AdviceSetup {
    fn wanted(&self) -> bool {
        self.configuration.is_some() || self.fluid.is_some() || self.nozzle.is_some()
    }
}

/// The multipart form of `POST /api/targets/preview`.
#[derive(ToSchema)]
#[allow(dead_code)] // documentation only
pub struct PreviewForm {
    /// The target file (SVG or CSV).
    #[schema(value_type = String, format = Binary)]
    target: Vec<u8>,
    /// Optional width to fit to, metres.
    #[schema(value_type = Option<f64>)]
    fit_width_m: Option<f64>,
    /// Optional JSON `{configuration, fluid, nozzle}` (as in a job spec): printability advice
    /// for that set-up.
    #[schema(value_type = Option<String>)]
    spec: Option<String>,
}

/// A normalised curve (the shape of `pattern::Polyline`).
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct PreviewCurve {
    /// The curve's vertices, metres, starting at (0, 0).
    pub points_m: Vec<[f64; 2]>,
    /// bridge[i]: segment i joins two strokes (drawn dashed).
    pub bridge: Vec<bool>,
}

/// A normalised target (the shape of `pattern::Target`).
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct TargetPreview {
    /// The curve.
    pub curve: PreviewCurve,
    /// Bounding-box width, m.
    pub width_m: f64,
    /// Bounding-box height, m.
    pub height_m: f64,
    /// Arc length, m.
    pub length_m: f64,
    /// Arc length of the bridges, m.
    pub bridge_length_m: f64,
    /// Drawn strokes.
    pub strokes: usize,
    /// What was ignored or changed on the way, then the printability advice's warnings.
    pub warnings: Vec<String>,
    /// Printability advice, when the request gave a set-up (`configuration`, `fluid` or
    /// `nozzle`): the thread's coil radius and laying speed at the nozzle height (`thread`,
    /// measured by the simulator), the target's smallest features (`features`), the expected
    /// print time and the warnings with suggested heights, widths and speeds
    /// (docs/contracts.md "Printability advice").
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schema(value_type = Option<Object>)]
    pub printability: Option<setup::advice::PrintabilityAdvice>,
}

/// A preset option.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct PresetOptionOut {
    /// Key in the target object.
    pub name: String,
    /// Default value (any JSON).
    #[schema(value_type = serde_json::Value)]
    pub default: Value,
    /// Meaning and unit.
    pub description: String,
}

/// A built-in target.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct PresetOut {
    /// The value of `"preset"`.
    pub name: String,
    /// The shape.
    pub description: String,
    /// Its options.
    pub options: Vec<PresetOptionOut>,
}

/// Liveness / readiness answer.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct Health {
    /// `ok` or `ready`.
    pub status: String,
}

/// Answer of `/readyz`: ready, and on which database.
#[derive(Debug, Serialize, ToSchema)]
pub struct Ready {
    /// `ready`.
    pub status: String,
    /// The job queue's backend: `sqlite` or `postgres`.
    pub database: String,
    /// The artifact store's kind: `file` or `s3`.
    pub artifact_store: String,
}

/// Filter and cursor of `GET /api/jobs`.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ListParams {
    /// Only jobs in this state.
    #[param(value_type = Option<JobState>)]
    state: Option<String>,
    /// Page size, 1 to 100 (default 20).
    #[param(value_type = Option<u32>, minimum = 1, maximum = 100)]
    limit: Option<String>,
    /// Opaque cursor from the previous page's `next`.
    after: Option<String>,
}

/// Resume point of `GET /api/jobs/{id}/events`.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct EventParams {
    /// Send only events after this id (same as the Last-Event-ID header, which wins).
    #[param(value_type = Option<i64>, minimum = 0)]
    after: Option<String>,
}

/// Which G-code `GET /api/jobs/{id}/gcode` sends.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct GcodeParams {
    /// A controller of the result (a rollout's `name`: `policy`, `follow`, `follow-lagged`,
    /// `follow-tangent`, `refine` when the job refined a plan): that controller's G-code.
    /// Without it, the delivered controller's (`delivered` in the result).
    #[param(pattern = "^[a-z][a-z-]{0,31}$", min_length = 1, max_length = 32)]
    controller: Option<String>,
}

// ---------------------------------------------------------------------------------------------
// Helpers

fn parse_id(raw: &str) -> Result<i64, ApiError> {
    raw.parse::<i64>().map_err(|_| {
        ApiError::new(
            StatusCode::NOT_FOUND,
            "job-not-found",
            "Job not found",
            format!("no job has id {raw:?} (ids are integers)"),
        )
        .with_field("id")
    })
}

async fn job_or_404(state: &AppState, id: i64) -> Result<JobRecord, ApiError> {
    state
        .queue
        .get(id)
        .await?
        .ok_or_else(|| ApiError::job_not_found(id))
}

pub(crate) fn is_multipart(headers: &HeaderMap) -> bool {
    headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.trim_start().starts_with("multipart/form-data"))
}

pub(crate) fn check_json_content_type(headers: &HeaderMap) -> Result<(), ApiError> {
    match headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
    {
        None => Ok(()),
        Some(ct) => {
            let essence = ct
                .split(';')
                .next()
                .unwrap_or("")
                .trim()
                .to_ascii_lowercase();
            if essence == "application/json" || essence.ends_with("+json") {
                Ok(())
            } else {
                Err(ApiError::new(
                    StatusCode::UNSUPPORTED_MEDIA_TYPE,
                    "unsupported-media-type",
                    "Unsupported media type",
                    format!("Content-Type {ct:?}: send application/json or multipart/form-data"),
                )
                .with_field("Content-Type"))
            }
        }
    }
}

/// Reads the body; a body over the limit answers 413.
pub(crate) async fn read_body(req: Request) -> Result<Bytes, ApiError> {
    Bytes::from_request(req, &()).await.map_err(|e| {
        let status = e.status();
        if status == StatusCode::PAYLOAD_TOO_LARGE {
            too_large()
        } else {
            ApiError::malformed(format!("could not read the body: {e}"))
        }
    })
}

fn too_large() -> ApiError {
    ApiError::new(
        StatusCode::PAYLOAD_TOO_LARGE,
        "body-too-large",
        "Request body too large",
        "the request body is larger than the server accepts",
    )
    .with_field("(body)")
}

pub(crate) fn parse_json_body(bytes: &[u8]) -> Result<Value, ApiError> {
    if bytes.iter().all(u8::is_ascii_whitespace) {
        return Err(ApiError::malformed(
            "the body is empty: send a JSON job spec",
        ));
    }
    serde_json::from_slice::<Value>(bytes)
        .map_err(|e| ApiError::malformed(format!("malformed JSON: {e}")))
}

/// A target from an uploaded file: SVG or CSV (or target JSON), by name then by content.
fn target_from_upload(bytes: &[u8], file_name: &str) -> Result<TargetSpec, ApiError> {
    let text = std::str::from_utf8(bytes)
        .map_err(|_| ApiError::invalid("target", "the target file is not UTF-8 text"))?;
    let lower = file_name.to_ascii_lowercase();
    let head = text.trim_start_matches('\u{feff}').trim_start();
    if lower.ends_with(".svg") || (!lower.ends_with(".csv") && head.starts_with('<')) {
        Ok(TargetSpec::Svg { svg: text.into() })
    } else if lower.ends_with(".csv") || head.starts_with("x_m") {
        Ok(TargetSpec::Csv { csv: text.into() })
    } else if lower.ends_with(".json") || head.starts_with('{') {
        serde_json::from_str::<TargetSpec>(text)
            .map_err(|e| ApiError::invalid("target", format!("not a target JSON: {e}")))
    } else {
        Err(ApiError::invalid(
            "target",
            format!("{file_name:?}: unknown target file format (expected .svg or .csv)"),
        ))
    }
}

fn multipart_error(e: axum::extract::multipart::MultipartError) -> ApiError {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        too_large()
    } else {
        ApiError::malformed(format!("malformed multipart body: {}", e.body_text()))
    }
}

/// Parts of a multipart upload: the `target` file and the other named text parts.
pub(crate) struct Upload {
    pub(crate) target: Option<(String, Bytes)>,
    pub(crate) fields: HashMap<String, String>,
    /// The file names the other parts came with, if any.
    pub(crate) file_names: HashMap<String, String>,
}

pub(crate) async fn read_multipart(req: Request) -> Result<Upload, ApiError> {
    let mut mp = Multipart::from_request(req, &())
        .await
        .map_err(|e| ApiError::malformed(format!("malformed multipart body: {}", e.body_text())))?;
    let mut up = Upload {
        target: None,
        fields: HashMap::new(),
        file_names: HashMap::new(),
    };
    while let Some(field) = mp.next_field().await.map_err(multipart_error)? {
        let name = field.name().unwrap_or("").to_string();
        let file_name = field.file_name().unwrap_or("").to_string();
        let data = field.bytes().await.map_err(multipart_error)?;
        if name == "target" {
            if up.target.is_some() {
                return Err(ApiError::invalid(
                    "target",
                    "the target part is given twice",
                ));
            }
            up.target = Some((file_name, data));
        } else {
            let text = String::from_utf8(data.to_vec())
                .map_err(|_| ApiError::invalid(name.clone(), "must be UTF-8 text"))?;
            if !file_name.is_empty() {
                up.file_names.insert(name.clone(), file_name);
            }
            if up.fields.insert(name.clone(), text).is_some() {
                return Err(ApiError::invalid(name, "this part is given twice"));
            }
        }
    }
    Ok(up)
}

/// The `spec` part of a multipart upload (a JSON object without `target`; absent = `{}`) with
/// the uploaded `target` file put in as its target.
pub(crate) fn spec_with_uploaded_target(up: &Upload) -> Result<Value, ApiError> {
    let (file_name, bytes) = up.target.as_ref().ok_or_else(|| {
        ApiError::invalid("target", "the multipart body needs a `target` file part")
    })?;
    let target = target_from_upload(bytes, file_name)?;
    let mut value = match up.fields.get("spec") {
        Some(text) => serde_json::from_str::<Value>(text)
            .map_err(|e| ApiError::invalid("spec", format!("malformed JSON: {e}")))?,
        None => Value::Object(Default::default()),
    };
    let obj = value
        .as_object_mut()
        .ok_or_else(|| ApiError::invalid("spec", "must be a JSON object"))?;
    if obj.contains_key("target") {
        return Err(ApiError::invalid(
            "spec.target",
            "the target comes from the uploaded file; leave it out of `spec`",
        ));
    }
    obj.insert(
        "target".into(),
        serde_json::to_value(&target).map_err(ApiError::internal)?,
    );
    Ok(value)
}

/// A multipart text part holding a number of metres (`None` when the part is absent).
fn metres_part(fields: &HashMap<String, String>, name: &str) -> Result<Option<f64>, ApiError> {
    fields
        .get(name)
        .map(|w| {
            w.trim()
                .parse::<f64>()
                .map_err(|_| ApiError::invalid(name, "must be a number of metres"))
        })
        .transpose()
}

/// A JSON request body as `T`; a refusal names the offending field (`(body)` for the whole).
pub(crate) async fn json_body<T: serde::de::DeserializeOwned>(req: Request) -> Result<T, ApiError> {
    check_json_content_type(req.headers())?;
    let bytes = read_body(req).await?;
    let value = parse_json_body(&bytes)?;
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        ApiError::invalid(
            if path == "." { "(body)".into() } else { path },
            e.inner().to_string(),
        )
    })
}

fn normalisation(
    spec_fit: &jobs::FitSpec,
    machine: &serde_json::Map<String, Value>,
) -> Result<pattern::Normalisation, ApiError> {
    let mut norm = pattern::Normalisation {
        fit_width_m: spec_fit.width_m,
        ..Default::default()
    };
    let profile: pattern::gcode::MachineProfile =
        serde_path_to_error_value(Value::Object(machine.clone()), "machine")?;
    profile.validate().map_err(|e| match e {
        pattern::gcode::GcodeError::InvalidProfile { field, reason } => {
            ApiError::invalid(format!("machine.{field}"), reason)
        }
        other => ApiError::invalid("machine", other.to_string()),
    })?;
    norm.bed_size_m = [profile.bed_size_m[0], profile.bed_size_m[1]];
    Ok(norm)
}

fn serde_path_to_error_value<T: serde::de::DeserializeOwned>(
    value: Value,
    prefix: &str,
) -> Result<T, ApiError> {
    serde_json::from_value::<T>(value).map_err(|e| {
        let msg = e.to_string();
        let field = msg
            .strip_prefix("unknown field `")
            .and_then(|r| r.split('`').next())
            .map(|f| format!("{prefix}.{f}"))
            .unwrap_or_else(|| prefix.to_string());
        ApiError::invalid(field, msg)
    })
}

/// Validates the target with `pattern` exactly as the worker will load it.
pub(crate) fn load_target(
    target: &TargetSpec,
    fit: &jobs::FitSpec,
    machine: &serde_json::Map<String, Value>,
) -> Result<pattern::Target, ApiError> {
    let norm = normalisation(fit, machine)?;
    let value = serde_json::to_value(target).map_err(ApiError::internal)?;
    let spec: pattern::TargetSpec =
        serde_json::from_value(value).map_err(|e| ApiError::invalid("target", e.to_string()))?;
    pattern::load_target(&spec, &norm).map_err(|e| pattern_error(&e))
}

/// A list's `limit` query parameter: 1 to 100, default 20.
pub(crate) fn page_limit(raw: Option<&str>) -> Result<u32, ApiError> {
    match raw {
        None => Ok(20),
        Some(l) => match l.parse::<u32>() {
            Ok(n) if (1..=100).contains(&n) => Ok(n),
            _ => Err(ApiError::invalid(
                "limit",
                format!("{l:?} is not an integer in [1, 100]"),
            )),
        },
    }
}

/// A list's `after` cursor (`PREFIX<id>`, from a previous page's `next`) as the id to list below.
pub(crate) fn page_cursor(raw: Option<&str>, prefix: char) -> Result<Option<i64>, ApiError> {
    raw.map(|c| {
        c.strip_prefix(prefix)
            .and_then(|n| n.parse::<i64>().ok())
            .filter(|n| *n > 0)
            .ok_or_else(|| ApiError::invalid("after", "not a cursor from a previous page"))
    })
    .transpose()
}

/// The `Idempotency-Key` header, if given: 1 to 255 visible ASCII characters.
pub(crate) fn idempotency_key(headers: &HeaderMap) -> Result<Option<String>, ApiError> {
    let Some(v) = headers.get("idempotency-key") else {
        return Ok(None);
    };
    let key = v
        .to_str()
        .map_err(|_| ApiError::invalid("Idempotency-Key", "must be visible ASCII"))?
        .trim()
        .to_string();
    if key.is_empty() || key.len() > 255 {
        return Err(ApiError::invalid(
            "Idempotency-Key",
            "must be 1 to 255 characters",
        ));
    }
    Ok(Some(key))
}

// ---------------------------------------------------------------------------------------------
// Jobs

/// Create a job from a JSON spec, or from a multipart upload (a `target` SVG/CSV file and an
/// optional `spec` JSON part). A repeated `Idempotency-Key` returns the first job (200).
#[utoipa::path(
    post,
    path = "/api/jobs",
    tag = "jobs",
    params(("Idempotency-Key" = Option<String>, Header, description = "Retry-safe creation: the same key returns the same job")),
    request_body(
        description = "A job spec (JSON), or multipart/form-data with a `target` file and a `spec` JSON part",
        content((JobSpec = "application/json"), (JobForm = "multipart/form-data"))
    ),
    responses(
        (status = 201, description = "Created", body = JobOut, headers(("Location" = String, description = "URL of the job"))),
        (status = 200, description = "An earlier job with the same Idempotency-Key", body = JobOut),
        (status = 400, description = "Malformed body", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Token required", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Idempotency-Key reused with another spec", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body too large", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Unsupported media type", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid spec or target", body = Problem, content_type = "application/problem+json"),
    ),
    security((), ("bearer" = []))
)]
async fn create_job(State(state): State<AppState>, req: Request) -> Result<Response, ApiError> {
    let headers = req.headers().clone();
    let idempotency_key = idempotency_key(&headers)?;
    let spec = if is_multipart(&headers) {
        let up = read_multipart(req).await?;
        if let Some(extra) = up.fields.keys().find(|k| k.as_str() != "spec") {
            return Err(ApiError::invalid(
                extra.clone(),
                "unknown part: send `target` (file) and `spec` (JSON)",
            ));
        }
        JobSpec::from_value(spec_with_uploaded_target(&up)?)?
    } else {
        check_json_content_type(&headers)?;
        let bytes = read_body(req).await?;
        let value = parse_json_body(&bytes)?;
        if !value.is_object() {
            return Err(ApiError::invalid(
                "(body)",
                "the job spec must be a JSON object",
            ));
        }
        JobSpec::from_value(value)?
    };
    let spec = spec.normalised()?;
    load_target(&spec.target, &spec.fit, &spec.machine)?;
    let enq = state
        .queue
        .enqueue(
            spec,
            jobs::EnqueueOptions {
                idempotency_key,
                ..Default::default()
            },
        )
        .await?;
    let job = job_or_404(&state, enq.id).await?;
    let location = format!("/api/jobs/{}", enq.id);
    let status = if enq.created {
        metrics::counter!("ropetrick_jobs_created_total").increment(1);
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    let mut resp = (status, Json(JobOut::from(job))).into_response();
    resp.headers_mut().insert(
        header::LOCATION,
        HeaderValue::from_str(&location).map_err(ApiError::internal)?,
    );
    Ok(resp)
}

/// List jobs, newest first, with a cursor (`next`) and an optional state filter.
#[utoipa::path(
    get,
    path = "/api/jobs",
    tag = "jobs",
    params(ListParams),
    responses(
        (status = 200, description = "A page of jobs", body = JobPage, headers(("Link" = String, description = "rel=\"next\" when there is a next page"))),
        (status = 400, description = "Malformed query string", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Bad filter or cursor", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn list_jobs(
    State(state): State<AppState>,
    Query(params): Query<ListParams>,
) -> Result<Response, ApiError> {
    let filter = match params.state.as_deref() {
        None => None,
        Some(s) => Some(
            s.parse::<JobState>()
                .map_err(|reason| ApiError::invalid("state", reason))?,
        ),
    };
    let limit = page_limit(params.limit.as_deref())?;
    let before_id = page_cursor(params.after.as_deref(), 'j')?;
    let rows = state
        .queue
        .list(&ListQuery {
            state: filter,
            before_id,
            limit: limit + 1,
        })
        .await?;
    let has_more = rows.len() > limit as usize;
    let items: Vec<JobOut> = rows
        .into_iter()
        .take(limit as usize)
        .map(JobOut::from)
        .collect();
    let next = (has_more && !items.is_empty()).then(|| {
        let last = items.last().map_or(0, |j| j.id);
        let mut url = format!("/api/jobs?limit={limit}&after=j{last}");
        if let Some(s) = filter {
            url.push_str(&format!("&state={s}"));
        }
        url
    });
    let mut resp = Json(JobPage {
        items,
        next: next.clone(),
    })
    .into_response();
    if let Some(n) = next
        && let Ok(v) = HeaderValue::from_str(&format!("<{n}>; rel=\"next\""))
    {
        resp.headers_mut().insert(header::LINK, v);
    }
    Ok(resp)
}

/// One job: state, progress, attempts, timestamps, error.
#[utoipa::path(
    get,
    path = "/api/jobs/{id}",
    tag = "jobs",
    params(("id" = i64, Path, description = "Job id")),
    responses(
        (status = 200, description = "The job", body = JobOut),
        (status = 404, description = "Unknown job", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn get_job(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<JobOut>, ApiError> {
    let id = parse_id(&id)?;
    Ok(Json(job_or_404(&state, id).await?.into()))
}

/// Ask to cancel: a queued job is cancelled at once (200, state cancelled); a running one
/// stops after its current episode (202, state running, `cancel_requested` true).
#[utoipa::path(
    post,
    path = "/api/jobs/{id}/cancel",
    tag = "jobs",
    params(("id" = i64, Path, description = "Job id")),
    responses(
        (status = 200, description = "Cancelled", body = JobOut),
        (status = 202, description = "Cancel requested; the worker stops between episodes", body = JobOut),
        (status = 401, description = "Token required", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "Unknown job", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The job already finished", body = Problem, content_type = "application/problem+json"),
    ),
    security((), ("bearer" = []))
)]
async fn cancel_job(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let id = parse_id(&id)?;
    let now = state.queue.cancel(id).await?;
    let job = job_or_404(&state, id).await?;
    let status = if now == JobState::Cancelled {
        StatusCode::OK
    } else {
        StatusCode::ACCEPTED
    };
    Ok((status, Json(JobOut::from(job))).into_response())
}

struct EventCursor {
    state: AppState,
    id: i64,
    last: i64,
    buf: VecDeque<jobs::JobEvent>,
    done: bool,
    shutdown: tokio::sync::watch::Receiver<bool>,
    /// Subscribed before the first read, so no notification falls between a read and a wait.
    wakes: Option<tokio::sync::broadcast::Receiver<i64>>,
}

fn sse_event(ev: &jobs::JobEvent) -> Event {
    let data = serde_json::json!({
        "id": ev.id,
        "job_id": ev.job_id,
        "attempt": ev.attempt,
        "kind": ev.kind,
        "created_at": ev.created_at,
        "payload": ev.payload,
    });
    Event::default()
        .id(ev.id.to_string())
        .event(match ev.kind {
            EventKind::State => "state",
            EventKind::Progress => "progress",
        })
        .data(data.to_string())
}

async fn next_event(mut c: EventCursor) -> Option<(Result<Event, Infallible>, EventCursor)> {
    loop {
        if let Some(ev) = c.buf.pop_front() {
            c.last = ev.id;
            let out = sse_event(&ev);
            return Some((Ok(out), c));
        }
        if c.done || *c.shutdown.borrow() {
            return None;
        }
        // Read the state before the events: a terminal state seen here means its state event
        // is already in the table, so an empty read after it really is the end.
        let terminal = match c.state.queue.get(c.id).await {
            Ok(Some(job)) => job.state.is_terminal().then_some(job.state),
            Ok(None) => return None,
            Err(e) => {
                tracing::warn!(job = c.id, error = %e, "SSE: reading the job failed");
                None
            }
        };
        match c.state.queue.events_after(c.id, c.last, 500).await {
            Ok(evs) if !evs.is_empty() => {
                c.buf.extend(evs);
                continue;
            }
            Ok(_) => {}
            Err(e) => tracing::warn!(job = c.id, error = %e, "SSE: reading events failed"),
        }
        if let Some(st) = terminal {
            c.done = true;
            let ev = Event::default()
                .event("done")
                .data(serde_json::json!({"job_id": c.id, "state": st}).to_string());
            return Some((Ok(ev), c));
        }
        let poll = c.state.sse_poll;
        let id = c.id;
        match &mut c.wakes {
            // Woken by this job's next event; the poll stays as a fallback for a lost
            // notification, ten times slower.
            Some(wakes) => {
                let this_job = async {
                    loop {
                        match wakes.recv().await {
                            Ok(job) if job == id => return,
                            Ok(_) => {}
                            Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => return,
                            Err(tokio::sync::broadcast::error::RecvError::Closed) => {
                                std::future::pending::<()>().await
                            }
                        }
                    }
                };
                tokio::select! {
                    _ = this_job => {}
                    _ = tokio::time::sleep(poll * 10) => {}
                    _ = c.shutdown.changed() => return None,
                }
            }
            None => {
                tokio::select! {
                    _ = tokio::time::sleep(poll) => {}
                    _ = c.shutdown.changed() => return None,
                }
            }
        }
    }
}

/// Server-sent events of a job: `state` and `progress` events (id = event id; data JSON
/// {id, job_id, attempt, kind, created_at, payload}), then `done` once the job is finished.
/// Reconnect with `Last-Event-ID` (or `?after=`) to resume without gaps or repeats.
#[utoipa::path(
    get,
    path = "/api/jobs/{id}/events",
    tag = "jobs",
    params(
        ("id" = i64, Path, description = "Job id"),
        ("Last-Event-ID" = Option<i64>, Header, description = "Resume after this event id"),
        EventParams
    ),
    responses(
        (status = 200, description = "text/event-stream of state, progress and done events", content_type = "text/event-stream", body = String),
        (status = 400, description = "Malformed query string", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "Unknown job", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Bad Last-Event-ID or after", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn job_events(
    State(state): State<AppState>,
    Path(id): Path<String>,
    Query(params): Query<EventParams>,
    headers: HeaderMap,
) -> Result<Sse<impl Stream<Item = Result<Event, Infallible>>>, ApiError> {
    let id = parse_id(&id)?;
    job_or_404(&state, id).await?;
    let parse = |field: &'static str, raw: &str| {
        raw.trim()
            .parse::<i64>()
            .ok()
            .filter(|n| *n >= 0)
            .ok_or_else(|| ApiError::invalid(field, "must be a non-negative integer event id"))
    };
    let last = match headers.get("last-event-id") {
        Some(v) => parse(
            "Last-Event-ID",
            v.to_str()
                .map_err(|_| ApiError::invalid("Last-Event-ID", "must be ASCII"))?,
        )?,
        None => match params.after.as_deref() {
            Some(a) => parse("after", a)?,
            None => 0,
        },
    };
    let cursor = EventCursor {
        shutdown: state.shutdown.clone(),
        wakes: state.event_wakes.as_ref().map(|w| w.subscribe()),
        state,
        id,
        last,
        buf: VecDeque::new(),
        done: false,
    };
    let stream = futures_util::stream::unfold(cursor, next_event);
    Ok(Sse::new(stream).keep_alive(KeepAlive::new().interval(Duration::from_secs(15))))
}

/// The artifact path (its row's, a key of the artifact store) of a finished job's artifact, or
/// the reason there is none.
async fn artifact_file(state: &AppState, id: i64, kind: ArtifactKind) -> Result<PathBuf, ApiError> {
    let job = job_or_404(state, id).await?;
    let artifact = state.queue.latest_artifact(id, kind).await?;
    match (artifact, job.state) {
        (Some(a), _) if kind == ArtifactKind::Checkpoint || job.state == JobState::Succeeded => {
            Ok(PathBuf::from(a.path))
        }
        (_, JobState::Succeeded) => Err(ApiError::new(
            StatusCode::NOT_FOUND,
            "artifact-missing",
            "Artifact missing",
            format!("job {id} succeeded but recorded no {}", kind.file_name()),
        )),
        (_, st) => Err(ApiError::conflict(format!(
            "job {id} is {st}: {} exists only once it has succeeded",
            kind.file_name()
        ))
        .with_field("id")),
    }
}

/// The whole artifact from the store: 404 when it is gone, 503 when the store does not answer.
async fn read_artifact(state: &AppState, path: &FsPath) -> Result<Bytes, ApiError> {
    state.store.read(path).await.map_err(store_error)
}

fn store_error(error: jobs::StoreError) -> ApiError {
    match error {
        jobs::StoreError::NotFound { .. } | jobs::StoreError::Io { .. } => ApiError::new(
            StatusCode::NOT_FOUND,
            "artifact-missing",
            "Artifact missing",
            format!("the artifact file is gone ({error})"),
        ),
        jobs::StoreError::Store(_) => ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "store-unavailable",
            "Artifact store unavailable",
            format!("the artifact store did not answer: {error}"),
        ),
        jobs::StoreError::Invalid { .. } => ApiError::internal(error),
    }
}

/// Sends an artifact from the store as it arrives (never held whole), with its length.
async fn send_file(
    state: &AppState,
    path: &FsPath,
    content_type: &'static str,
    download: Option<String>,
) -> Result<Response, ApiError> {
    let (size, stream) = state.store.read_stream(path).await.map_err(store_error)?;
    let mut resp = axum::body::Body::from_stream(stream).into_response();
    resp.headers_mut()
        .insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    resp.headers_mut()
        .insert(header::CONTENT_LENGTH, HeaderValue::from(size));
    if let Some(name) = download
        && let Ok(v) = HeaderValue::from_str(&format!("attachment; filename=\"{name}\""))
    {
        resp.headers_mut().insert(header::CONTENT_DISPOSITION, v);
    }
    Ok(resp)
}

/// The result of a succeeded job: metrics of the learned policy and of each baseline, the
/// deposited pattern, the nozzle path, the target as used, the reward curve.
#[utoipa::path(
    get,
    path = "/api/jobs/{id}/result",
    tag = "results",
    params(("id" = i64, Path, description = "Job id")),
    responses(
        (status = 200, description = "Result JSON (the trainer's TrainOutcome)", body = Object),
        (status = 404, description = "Unknown job or missing artifact", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The job has not succeeded", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn job_result(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let id = parse_id(&id)?;
    let path = artifact_file(&state, id, ArtifactKind::Result).await?;
    send_file(&state, &path, "application/json", None).await
}

/// G-code of the delivered nozzle path (attachment): the controller the result names in
/// `delivered`, the one with the lowest composite score. With `?controller=NAME`, the G-code of
/// that controller of the result instead (`policy` or a baseline's name).
#[utoipa::path(
    get,
    path = "/api/jobs/{id}/gcode",
    tag = "results",
    params(("id" = i64, Path, description = "Job id"), GcodeParams),
    responses(
        (status = 200, description = "G-code", content_type = "text/x-gcode", body = String),
        (status = 400, description = "Malformed query string", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "Unknown job, missing artifact, or no such controller (field `controller`, the detail lists those there are)", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The job has not succeeded", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn job_gcode(
    State(state): State<AppState>,
    Path(id): Path<String>,
    Query(params): Query<GcodeParams>,
) -> Result<Response, ApiError> {
    let id = parse_id(&id)?;
    let (path, download) = match params.controller {
        None => (
            artifact_file(&state, id, ArtifactKind::Gcode).await?,
            format!("ropetrick-job-{id}.gcode"),
        ),
        Some(name) => (
            controller_gcode(&state, id, &name).await?,
            format!("ropetrick-job-{id}-{name}.gcode"),
        ),
    };
    send_file(&state, &path, "text/x-gcode; charset=utf-8", Some(download)).await
}

/// A controller's name as the result and the `gcode/` directory spell it: a lowercase letter,
/// then up to 31 lowercase letters or `-` (so never a path).
fn is_controller_name(name: &str) -> bool {
    let mut chars = name.chars();
    chars.next().is_some_and(|c| c.is_ascii_lowercase())
        && name.len() <= 32
        && chars.all(|c| c.is_ascii_lowercase() || c == '-')
}

/// The controllers with a `<name>.gcode` file in a `gcode/` artifact directory, sorted.
async fn controllers_in(state: &AppState, dir: &FsPath) -> Result<Vec<String>, ApiError> {
    let files = state.store.list(dir).await.map_err(store_error)?;
    let mut names: Vec<String> = files
        .iter()
        .filter_map(|(file, _)| {
            file.to_str()
                .and_then(|f| f.strip_suffix(".gcode"))
                .filter(|s| is_controller_name(s))
                .map(str::to_string)
        })
        .collect();
    names.sort();
    Ok(names)
}

/// `gcode/<name>.gcode` of a succeeded job, or 404 naming `controller` with those there are.
async fn controller_gcode(state: &AppState, id: i64, name: &str) -> Result<PathBuf, ApiError> {
    // A job that succeeded before per-controller G-code existed has no such directory: that is
    // a controller that is not there, not a missing artifact.
    let dir = match artifact_file(state, id, ArtifactKind::ControllerGcode).await {
        Ok(dir) => Some(dir),
        Err(e) if e.kind == "artifact-missing" => None,
        Err(e) => return Err(e),
    };
    let available = match &dir {
        Some(d) => controllers_in(state, d).await?,
        None => Vec::new(),
    };
    if let Some(d) = &dir
        && is_controller_name(name)
        && available.iter().any(|c| c == name)
    {
        return Ok(d.join(format!("{name}.gcode")));
    }
    let shown: String = name.chars().take(40).collect();
    let shown = if shown.len() < name.len() {
        format!("{shown:?}…")
    } else {
        format!("{shown:?}")
    };
    let why = if is_controller_name(name) {
        format!("job {id} has no G-code of controller {shown}")
    } else {
        format!(
            "{shown} is not a controller name (a lowercase letter, then up to 31 lowercase letters or '-')"
        )
    };
    let there = if available.is_empty() {
        format!(
            "; job {id} recorded no per-controller G-code, only the delivered one (leave out `controller`)"
        )
    } else {
        format!("; available: {}", available.join(", "))
    };
    Err(ApiError::new(
        StatusCode::NOT_FOUND,
        "controller-not-found",
        "Controller not found",
        format!("{why}{there}"),
    )
    .with_field("controller"))
}

/// The deposited pattern over the target, as SVG.
#[utoipa::path(
    get,
    path = "/api/jobs/{id}/pattern.svg",
    tag = "results",
    params(("id" = i64, Path, description = "Job id")),
    responses(
        (status = 200, description = "SVG", content_type = "image/svg+xml", body = String),
        (status = 404, description = "Unknown job or missing artifact", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The job has not succeeded", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn job_pattern_svg(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let id = parse_id(&id)?;
    let path = artifact_file(&state, id, ArtifactKind::PatternSvg).await?;
    send_file(&state, &path, "image/svg+xml", None).await
}

/// The newest policy checkpoint (a tar of the checkpoint directory), also while running.
#[utoipa::path(
    get,
    path = "/api/jobs/{id}/policy",
    tag = "results",
    params(("id" = i64, Path, description = "Job id")),
    responses(
        (status = 200, description = "Checkpoint as a tar archive", content_type = "application/x-tar", body = Vec<u8>),
        (status = 404, description = "Unknown job or missing artifact", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "No checkpoint yet", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn job_policy(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let id = parse_id(&id)?;
    let path = artifact_file(&state, id, ArtifactKind::Checkpoint).await?;
    let name = format!("ropetrick-job-{id}-policy.tar");
    let files = state.store.list(&path).await.map_err(store_error)?;
    if !files.is_empty() {
        // A checkpoint is a directory: its files, read from the store, become one tar.
        let mut contents = Vec::with_capacity(files.len());
        for (file, _) in &files {
            contents.push((file.clone(), read_artifact(&state, &path.join(file)).await?));
        }
        let tar = tokio::task::spawn_blocking(move || -> std::io::Result<Vec<u8>> {
            let mut builder = tar::Builder::new(Vec::new());
            for (file, bytes) in contents {
                let mut header = tar::Header::new_gnu();
                header.set_size(bytes.len() as u64);
                header.set_mode(0o644);
                header.set_cksum();
                builder.append_data(
                    &mut header,
                    FsPath::new("checkpoint").join(file),
                    &bytes[..],
                )?;
            }
            builder.into_inner()
        })
        .await
        .map_err(ApiError::internal)?
        .map_err(ApiError::internal)?;
        let mut resp = tar.into_response();
        resp.headers_mut().insert(
            header::CONTENT_TYPE,
            HeaderValue::from_static("application/x-tar"),
        );
        if let Ok(v) = HeaderValue::from_str(&format!("attachment; filename=\"{name}\"")) {
            resp.headers_mut().insert(header::CONTENT_DISPOSITION, v);
        }
        Ok(resp)
    } else {
        send_file(&state, &path, "application/octet-stream", Some(name)).await
    }
}

// ---------------------------------------------------------------------------------------------
// Targets

/// The built-in targets and their options.
#[utoipa::path(
    get,
    path = "/api/presets",
    tag = "targets",
    responses((status = 200, description = "Presets", body = Vec<PresetOut>))
)]
async fn list_presets() -> Json<Vec<PresetOut>> {
    Json(
        pattern::presets()
            .into_iter()
            .map(|p| PresetOut {
                name: p.name,
                description: p.description,
                options: p
                    .options
                    .into_iter()
                    .map(|o| PresetOptionOut {
                        name: o.name,
                        default: o.default,
                        description: o.description,
                    })
                    .collect(),
            })
            .collect(),
    )
}

/// Parse and normalise a target without creating a job (JSON {target, fit} or multipart
/// with a `target` file and an optional `fit_width_m` part).
#[utoipa::path(
    post,
    path = "/api/targets/preview",
    tag = "targets",
    request_body(
        content((PreviewRequest = "application/json"), (PreviewForm = "multipart/form-data"))
    ),
    responses(
        (status = 200, description = "The normalised target", body = TargetPreview),
        (status = 400, description = "Malformed body", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Token required", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body too large", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Unsupported media type", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid target", body = Problem, content_type = "application/problem+json"),
    ),
    security((), ("bearer" = []))
)]
async fn preview_target(req: Request) -> Result<Json<TargetPreview>, ApiError> {
    let (target, fit, advice_setup) = if is_multipart(req.headers()) {
        let up = read_multipart(req).await?;
        if let Some(extra) = up
            .fields
            .keys()
            .find(|k| !matches!(k.as_str(), "fit_width_m" | "spec"))
        {
            return Err(ApiError::invalid(
                extra.clone(),
                "unknown part: send `target`, `fit_width_m` and `spec`",
            ));
        }
        let (file_name, bytes) = up.target.ok_or_else(|| {
            ApiError::invalid("target", "the multipart body needs a `target` file part")
        })?;
        let width_m = metres_part(&up.fields, "fit_width_m")?;
        let advice_setup = match up.fields.get("spec") {
            None => AdviceSetup::default(),
            Some(text) => {
                let de = &mut serde_json::Deserializer::from_str(text);
                serde_path_to_error::deserialize(de).map_err(|e| {
                    let path = e.path().to_string();
                    ApiError::invalid(
                        if path == "." {
                            "spec".into()
                        } else {
                            format!("spec.{path}")
                        },
                        e.inner().to_string(),
                    )
                })?
            }
        };
        (
            target_from_upload(&bytes, &file_name)?,
            jobs::FitSpec { width_m },
            advice_setup,
        )
    } else {
        let body: PreviewRequest = json_body(req).await?;
        let advice_setup = AdviceSetup {
            configuration: body.configuration,
            fluid: body.fluid,
            nozzle: body.nozzle,
        };
        (body.target, body.fit, advice_setup)
    };
    // The same shape and range checks as a job spec.
    let mut probe = JobSpec::new(target);
    probe.fit = fit;
    let wanted = advice_setup.wanted();
    if let Some(c) = advice_setup.configuration {
        probe.configuration = c;
    }
    if let Some(f) = advice_setup.fluid {
        probe.fluid = f;
    }
    if let Some(n) = advice_setup.nozzle {
        probe.nozzle = n;
    }
    let probe = probe.normalised()?;
    let t = load_target(&probe.target, &probe.fit, &probe.machine)?;
    let mut warnings = t.warnings.clone();
    let printability = if wanted {
        let advice = advise(probe, t.clone()).await?;
        warnings.extend(advice.warnings.iter().map(|w| w.message.clone()));
        Some(advice)
    } else {
        None
    };
    Ok(Json(TargetPreview {
        curve: PreviewCurve {
            points_m: t.curve.points_m.clone(),
            bridge: t.curve.bridge.clone(),
        },
        width_m: t.width_m,
        height_m: t.height_m,
        length_m: t.length_m,
        bridge_length_m: t.bridge_length_m,
        strokes: t.strokes,
        warnings,
        printability,
    }))
}

/// Printability advice on a blocking thread, one at a time: a new fluid or height costs a
/// simulation of up to about a second (then it is cached), and a burst of previews must not
/// take every core from the API.
async fn advise(
    spec: JobSpec,
    target: pattern::Target,
) -> Result<setup::advice::PrintabilityAdvice, ApiError> {
    static ONE_AT_A_TIME: std::sync::OnceLock<tokio::sync::Semaphore> = std::sync::OnceLock::new();
    let _permit = ONE_AT_A_TIME
        .get_or_init(|| tokio::sync::Semaphore::new(1))
        .acquire()
        .await
        .map_err(ApiError::internal)?;
    tokio::task::spawn_blocking(move || setup::advice::printability(&spec, &target))
        .await
        .map_err(ApiError::internal)?
        .map_err(|e| ApiError::invalid(e.field, e.reason))
}

// ---------------------------------------------------------------------------------------------
// Physical prints compared

/// Body of `POST /api/jobs/{id}/prints`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PrintUpload {
    /// The traced print, as a target is given: `{"points_m": ...}`, `{"csv": ...}` or
    /// `{"svg": ...}` (SVG in its physical units).
    #[schema(schema_with = jobs::openapi::target_schema)]
    pub trace: TargetSpec,
    /// Its scale: fit it to this width (m); absent, the trace's own units are kept.
    #[serde(default)]
    pub fit: jobs::FitSpec,
    /// A name for it (at most 200 characters).
    #[serde(default)]
    pub label: Option<String>,
}

/// The multipart form of `POST /api/jobs/{id}/prints`.
#[derive(ToSchema)]
#[allow(dead_code)] // documentation only
pub struct PrintForm {
    /// The trace file (SVG, CSV or points JSON).
    #[schema(value_type = String, format = Binary)]
    trace: Vec<u8>,
    /// Optional width to fit it to, metres.
    #[schema(value_type = Option<f64>)]
    fit_width_m: Option<f64>,
    /// Optional name.
    #[schema(value_type = Option<String>)]
    label: Option<String>,
}

/// A stored print and its comparison.
#[derive(Debug, Serialize, ToSchema)]
pub struct PrintOut {
    /// Print id.
    pub id: i64,
    /// The job.
    pub job_id: i64,
    /// Its name.
    pub label: Option<String>,
    /// RFC 3339 UTC.
    pub created_at: String,
    /// `points_m` and `bridge` (the trace laid over the target by `fit`, in the result's
    /// simulator frame), `fit` {`rotation_rad`, `translation_m`, `reversed`, `rms_m`,
    /// `rotation_from_drawing_rad` (the same turn against the target as drawn)},
    /// `aligned_to` (`"target"`), `vs_target` and `vs_simulation` (the metrics of the print
    /// against the target and against the delivered controller's simulated deposit),
    /// `simulated_controller`, `trace_length_m` (docs/contracts.md "Prints").
    #[schema(value_type = Object)]
    pub comparison: Value,
}

impl From<jobs::PrintRecord> for PrintOut {
    fn from(r: jobs::PrintRecord) -> Self {
        PrintOut {
            id: r.id,
            job_id: r.job_id,
            label: r.label,
            created_at: r.created_at,
            comparison: r.comparison,
        }
    }
}

const MAX_PRINT_LABEL_CHARS: usize = 200;

/// An error about a print's trace names `trace...` where target loading says `target...`
/// (the scale and machine fields keep their names).
fn as_trace_error(mut err: ApiError) -> ApiError {
    err.field = Some(match err.field.take() {
        Some(f) if f.starts_with("target") => f.replacen("target", "trace", 1),
        Some(f) if f.starts_with("fit") || f.starts_with("machine") => f,
        _ => "trace".into(),
    });
    err
}

/// A pattern error about the trace.
fn trace_error(e: &pattern::PatternError) -> ApiError {
    as_trace_error(pattern_error(e))
}

/// Upload the trace of a physical print of a succeeded job: it is laid over the target by a
/// rigid fit (rotation and translation, no scaling; either direction), compared with the target
/// and with the delivered controller's simulated deposit by every metric, and stored. A refused
/// trace stores nothing.
#[utoipa::path(
    post,
    path = "/api/jobs/{id}/prints",
    tag = "results",
    params(("id" = i64, Path, description = "Job id")),
    request_body(
        content((PrintUpload = "application/json"), (PrintForm = "multipart/form-data"))
    ),
    responses(
        (status = 201, description = "Stored, with its comparison", body = PrintOut),
        (status = 400, description = "Malformed body", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Token required", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "Unknown job", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "The job has not succeeded", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body too large", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Unsupported media type", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid trace, scale or label", body = Problem, content_type = "application/problem+json"),
    ),
    security((), ("bearer" = []))
)]
async fn add_print(
    State(state): State<AppState>,
    Path(id): Path<String>,
    req: Request,
) -> Result<Response, ApiError> {
    let id = parse_id(&id)?;
    let job = job_or_404(&state, id).await?;
    let upload = if is_multipart(req.headers()) {
        let up = read_multipart(req).await?;
        if up.target.is_some() {
            return Err(ApiError::invalid(
                "target",
                "unknown part: the print's file part is `trace`",
            ));
        }
        if let Some(extra) = up
            .fields
            .keys()
            .find(|k| !matches!(k.as_str(), "trace" | "fit_width_m" | "label"))
        {
            return Err(ApiError::invalid(
                extra.clone(),
                "unknown part: send `trace`, `fit_width_m` and `label`",
            ));
        }
        let text = up
            .fields
            .get("trace")
            .ok_or_else(|| ApiError::invalid("trace", "the multipart body needs a `trace` part"))?;
        let width_m = metres_part(&up.fields, "fit_width_m")?;
        let file_name = up.file_names.get("trace").map_or("", String::as_str);
        let trace = target_from_upload(text.as_bytes(), file_name).map_err(as_trace_error)?;
        PrintUpload {
            trace,
            fit: jobs::FitSpec { width_m },
            label: up.fields.get("label").cloned(),
        }
    } else {
        json_body(req).await?
    };
    if let Some(label) = &upload.label
        && label.chars().count() > MAX_PRINT_LABEL_CHARS
    {
        return Err(ApiError::invalid(
            "label",
            format!("at most {MAX_PRINT_LABEL_CHARS} characters"),
        ));
    }
    if let Some(w) = upload.fit.width_m
        && !(w.is_finite() && w > 0.0)
    {
        return Err(ApiError::invalid(
            "fit.width_m",
            "must be a positive number of metres",
        ));
    }
    let machine = job.spec["machine"].as_object().cloned().unwrap_or_default();
    let trace = load_target(&upload.trace, &upload.fit, &machine).map_err(as_trace_error)?;
    let result_path = artifact_file(&state, id, ArtifactKind::Result).await?;
    let bytes = read_artifact(&state, &result_path).await?;
    let result: Value = serde_json::from_slice(&bytes).map_err(ApiError::internal)?;
    let comparison = tokio::task::spawn_blocking(move || compare_print(&trace.curve, &result))
        .await
        .map_err(ApiError::internal)??;
    let record = state
        .queue
        .add_print(id, upload.label.as_deref(), &comparison)
        .await?;
    let location = format!("/api/jobs/{id}/prints");
    Ok((
        StatusCode::CREATED,
        [(header::LOCATION, location)],
        Json(PrintOut::from(record)),
    )
        .into_response())
}

/// The polyline of a result's `{points_m, bridge}` object, or of a rollout's deposit.
fn result_polyline(value: &Value) -> Option<pattern::Polyline> {
    let points: Vec<[f64; 2]> = value
        .as_array()?
        .iter()
        .filter_map(|p| Some([p.get(0)?.as_f64()?, p.get(1)?.as_f64()?]))
        .collect();
    pattern::Polyline::new(points).ok()
}

/// The print laid over the result's target and compared with it and with the delivered
/// controller's deposit.
fn compare_print(trace: &pattern::Polyline, result: &Value) -> Result<Value, ApiError> {
    let target = result_polyline(&result["target"]["points_m"]).ok_or_else(|| {
        ApiError::conflict("the job's result holds no target to compare a print with")
            .with_field("id")
    })?;
    let delivered = result["delivered"]["controller"]
        .as_str()
        .unwrap_or("policy");
    let rollouts = std::iter::once(&result["policy"])
        .chain(result["baselines"].as_array().into_iter().flatten());
    let simulated = rollouts
        .into_iter()
        .find(|r| r["name"].as_str() == Some(delivered))
        .and_then(|r| result_polyline(&r["deposited"]));
    let fit = pattern::align::rigid_fit(trace, &target).ok_or_else(|| {
        ApiError::invalid("trace", "the trace is too short to be laid over the target")
    })?;
    let aligned = fit.apply_to(trace).map_err(|e| trace_error(&e))?;
    let opts = pattern::metrics::MetricOptions::default();
    let vs_target = pattern::metrics::evaluate(&target, &aligned, &opts).map_err(|e| {
        ApiError::invalid("trace", format!("cannot be compared with the target: {e}"))
    })?;
    let vs_simulation = match &simulated {
        Some(sim) => Some(
            pattern::metrics::evaluate(sim, &aligned, &opts).map_err(|e| {
                ApiError::invalid(
                    "trace",
                    format!("cannot be compared with the simulated deposit: {e}"),
                )
            })?,
        ),
        None => None,
    };
    // The fit lays the trace over the simulator's frame; the drawing as given (and the G-code)
    // is that frame turned by the result's heading. Results from before the field have none.
    let mut fit_json = serde_json::to_value(fit).map_err(ApiError::internal)?;
    fit_json["rotation_from_drawing_rad"] = match result["target_heading_rad"].as_f64() {
        Some(heading) => {
            let turn = fit.rotation_rad + heading;
            let tau = std::f64::consts::TAU;
            Value::from(turn - tau * (turn / tau).round())
        }
        None => Value::Null,
    };
    Ok(serde_json::json!({
        "points_m": aligned.points_m,
        "bridge": aligned.bridge,
        "trace_length_m": trace.length_m(),
        "fit": fit_json,
        "aligned_to": "target",
        "vs_target": vs_target,
        "vs_simulation": vs_simulation,
        "simulated_controller": simulated.as_ref().map(|_| delivered),
    }))
}

/// The prints stored with a job, oldest first.
#[utoipa::path(
    get,
    path = "/api/jobs/{id}/prints",
    tag = "results",
    params(("id" = i64, Path, description = "Job id")),
    responses(
        (status = 200, description = "The stored prints", body = [PrintOut]),
        (status = 404, description = "Unknown job", body = Problem, content_type = "application/problem+json"),
    )
)]
async fn list_prints(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<Vec<PrintOut>>, ApiError> {
    let id = parse_id(&id)?;
    job_or_404(&state, id).await?;
    let prints = state.queue.prints(id).await?;
    Ok(Json(prints.into_iter().map(PrintOut::from).collect()))
}

// ---------------------------------------------------------------------------------------------
// Service

/// Liveness: the process answers.
#[utoipa::path(get, path = "/healthz", tag = "service",
    responses((status = 200, description = "Alive", body = Health)))]
async fn healthz() -> Json<Health> {
    Json(Health {
        status: "ok".into(),
    })
}

/// Readiness: the database answers and its migrations are applied, and the artifact store
/// answers a listing.
#[utoipa::path(get, path = "/readyz", tag = "service",
    responses(
        (status = 200, description = "Ready", body = Ready),
        (status = 503, description = "Database or artifact store not ready", body = Problem, content_type = "application/problem+json"),
    ))]
async fn readyz(State(state): State<AppState>) -> Result<Json<Ready>, ApiError> {
    state.queue.ping().await.map_err(|e| {
        ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "not-ready",
            "Not ready",
            format!("the job database is not ready: {e}"),
        )
    })?;
    state.store.check().await.map_err(|e| {
        ApiError::new(
            StatusCode::SERVICE_UNAVAILABLE,
            "not-ready",
            "Not ready",
            format!("the artifact store is not ready: {e}"),
        )
    })?;
    let artifact_store = match state.store.url() {
        jobs::StoreUrl::File(_) => "file",
        jobs::StoreUrl::S3 { .. } => "s3",
    };
    Ok(Json(Ready {
        status: "ready".into(),
        database: state.queue.backend().as_str().into(),
        artifact_store: artifact_store.into(),
    }))
}

/// Prometheus metrics: request counts and latencies, jobs per state, oldest queued job age.
#[utoipa::path(get, path = "/metrics", tag = "service",
    responses((status = 200, description = "Prometheus text exposition", content_type = "text/plain", body = String)))]
async fn metrics(State(state): State<AppState>) -> Result<Response, ApiError> {
    let text = state.metrics.render(&state.queue).await?;
    Ok((
        [(
            header::CONTENT_TYPE,
            "text/plain; version=0.0.4; charset=utf-8",
        )],
        text,
    )
        .into_response())
}
