//! RFC 9457 problem details: the one error body of the API (`application/problem+json`), the
//! [`ApiError`] handlers return, and the layer that turns any other error response (axum
//! rejections, 404/405 of the router, 413 of the body limit) into a problem too.

use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Serialize;
use utoipa::ToSchema;

/// The media type of every error body.
pub const PROBLEM_JSON: &str = "application/problem+json";

/// An RFC 9457 problem document.
#[derive(Debug, Clone, Serialize, serde::Deserialize, ToSchema)]
pub struct Problem {
    /// A stable URI naming the kind of problem, e.g. `/problems/invalid-spec`.
    #[serde(rename = "type")]
    pub kind: String,
    /// Short summary of the kind.
    pub title: String,
    /// The HTTP status.
    pub status: u16,
    /// What went wrong this time, in words a user can act on.
    pub detail: String,
    /// The offending field (dotted path), when one is to blame.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
    /// The same as a list (one entry today), for clients that show errors per field.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub errors: Option<Vec<FieldError>>,
}

/// One field-level error of a problem.
#[derive(Debug, Clone, Serialize, serde::Deserialize, ToSchema)]
pub struct FieldError {
    /// Dotted path of the field.
    pub field: String,
    /// Why it was refused.
    pub reason: String,
}

/// An error a handler returns; rendered as a [`Problem`].
#[derive(Debug, Clone)]
pub struct ApiError {
    /// HTTP status.
    pub status: StatusCode,
    /// Problem kind slug (`invalid-spec` → `/problems/invalid-spec`).
    pub kind: &'static str,
    /// Short title.
    pub title: &'static str,
    /// Detail.
    pub detail: String,
    /// Offending field.
    pub field: Option<String>,
}

impl ApiError {
    /// A problem with every part given.
    pub fn new(
        status: StatusCode,
        kind: &'static str,
        title: &'static str,
        detail: impl Into<String>,
    ) -> Self {
        Self {
            status,
            kind,
            title,
            detail: detail.into(),
            field: None,
        }
    }

    /// Names the offending field.
    pub fn with_field(mut self, field: impl Into<String>) -> Self {
        self.field = Some(field.into());
        self
    }

    /// 422: a field is invalid.
    pub fn invalid(field: impl Into<String>, detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid-spec",
            "Invalid request field",
            detail,
        )
        .with_field(field)
    }

    /// 400: the body is not well-formed.
    pub fn malformed(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::BAD_REQUEST,
            "malformed-body",
            "Malformed request body",
            detail,
        )
        .with_field("(body)")
    }

    /// 404: no such job.
    pub fn job_not_found(id: i64) -> Self {
        Self::new(
            StatusCode::NOT_FOUND,
            "job-not-found",
            "Job not found",
            format!("no job has id {id}"),
        )
        .with_field("id")
    }

    /// 404: no such study (`id` as given: a number, or the raw text that is not one).
    pub fn study_not_found(id: impl std::fmt::Display) -> Self {
        Self::new(
            StatusCode::NOT_FOUND,
            "study-not-found",
            "Study not found",
            format!("no study has id {id}"),
        )
        .with_field("id")
    }

    /// 409: the job's state forbids the action.
    pub fn conflict(detail: impl Into<String>) -> Self {
        Self::new(
            StatusCode::CONFLICT,
            "state-conflict",
            "The job's state forbids this",
            detail,
        )
    }

    /// 500: something on our side (never for client input).
    pub fn internal(detail: impl std::fmt::Display) -> Self {
        tracing::error!(error = %detail, "internal error");
        Self::new(
            StatusCode::INTERNAL_SERVER_ERROR,
            "internal",
            "Internal server error",
            "the server failed; the log has the details",
        )
    }

    /// The problem document.
    pub fn problem(&self) -> Problem {
        Problem {
            kind: format!("/problems/{}", self.kind),
            title: self.title.to_string(),
            status: self.status.as_u16(),
            detail: self.detail.clone(),
            field: self.field.clone(),
            errors: self.field.as_ref().map(|f| {
                vec![FieldError {
                    field: f.clone(),
                    reason: self.detail.clone(),
                }]
            }),
        }
    }
}

impl std::fmt::Display for ApiError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} {}: {}", self.status.as_u16(), self.kind, self.detail)
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let body = serde_json::to_vec(&self.problem()).unwrap_or_default();
        let mut resp = (self.status, body).into_response();
        resp.headers_mut()
            .insert(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON));
        if self.status == StatusCode::SERVICE_UNAVAILABLE {
            resp.headers_mut()
                .insert(header::RETRY_AFTER, HeaderValue::from_static("1"));
        }
        if self.status == StatusCode::UNAUTHORIZED {
            resp.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"ropetrick\""),
            );
        }
        resp
    }
}

impl From<jobs::QueueError> for ApiError {
    fn from(e: jobs::QueueError) -> Self {
        use jobs::QueueError as Q;
        if e.is_busy() {
            // transient: a 503 the client may retry, not a server failure
            return ApiError::new(
                StatusCode::SERVICE_UNAVAILABLE,
                "database-busy",
                "The database is busy",
                format!(
                    "another process held the database's write lock (or every connection) for longer than the queue's busy timeout; nothing was changed: retry in a moment ({e})"
                ),
            );
        }
        match e {
            Q::Spec(s) => ApiError::invalid(s.field, s.reason),
            Q::NotFound(id) => ApiError::job_not_found(id),
            Q::Conflict { id, state, action } => {
                ApiError::conflict(format!("job {id} is {state}: cannot {action}")).with_field("id")
            }
            Q::IdempotencyConflict { key, existing_id } => ApiError::new(
                StatusCode::CONFLICT,
                "idempotency-key-reused",
                "Idempotency key reused",
                format!(
                    "Idempotency-Key {key:?} was already used for job {existing_id} with a different spec"
                ),
            )
            .with_field("Idempotency-Key"),
            Q::Invalid { field, reason } => ApiError::invalid(field, reason),
            Q::StudyNotFound(id) => ApiError::study_not_found(id),
            Q::StudyFinished(id) => ApiError::conflict(format!(
                "study {id} has finished: every job of it is succeeded, failed or cancelled"
            ))
            .with_field("id"),
            Q::StudyIdempotencyConflict { key, existing_id } => ApiError::new(
                StatusCode::CONFLICT,
                "idempotency-key-reused",
                "Idempotency key reused",
                format!(
                    "Idempotency-Key {key:?} was already used for study {existing_id} with a different request"
                ),
            )
            .with_field("Idempotency-Key"),
            other => ApiError::internal(other),
        }
    }
}

impl From<jobs::SpecError> for ApiError {
    fn from(e: jobs::SpecError) -> Self {
        ApiError::invalid(e.field, e.reason)
    }
}

/// A target the `pattern` crate refused: 422 naming the field under `target`.
pub fn pattern_error(e: &pattern::PatternError) -> ApiError {
    use pattern::PatternError as P;
    let (kind, title, field) = match e {
        P::UnknownPreset(_) => (
            "unknown-preset",
            "Unknown preset",
            "target.preset".to_string(),
        ),
        P::MalformedSvg(_) => ("invalid-svg", "Invalid SVG", "target.svg".to_string()),
        P::NothingDrawable(_) => ("invalid-target", "Invalid target", "target".to_string()),
        P::TooFewPoints { field, .. }
        | P::ZeroLength { field }
        | P::NonFinite { field }
        | P::TooManyVertices { field, .. }
        | P::TooLarge { field, .. }
        | P::InvalidField { field, .. } => (
            "invalid-target",
            "Invalid target",
            if field.starts_with("target") {
                field.clone()
            } else {
                format!("target.{field}")
            },
        ),
        P::LargerThanBed { .. } => (
            "target-too-large",
            "Target larger than the bed",
            "fit.width_m".to_string(),
        ),
        P::UnknownFormat(_) => (
            "invalid-target",
            "Unknown target file format",
            "target".to_string(),
        ),
    };
    ApiError::new(StatusCode::UNPROCESSABLE_ENTITY, kind, title, e.to_string()).with_field(field)
}

/// Middleware body: any error response that is not problem+json yet becomes one (keeps the
/// status). Covers axum's plain-text rejections, 404/405 and the body limit's 413.
pub async fn problem_for_plain_errors(resp: Response) -> Response {
    let status = resp.status();
    if !(status.is_client_error() || status.is_server_error()) {
        return resp;
    }
    let is_problem = resp
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with(PROBLEM_JSON));
    if is_problem {
        return resp;
    }
    let (parts, body) = resp.into_parts();
    let text = axum::body::to_bytes(body, 64 * 1024)
        .await
        .map(|b| String::from_utf8_lossy(&b).into_owned())
        .unwrap_or_default();
    let (kind, title, default_detail) = match status {
        StatusCode::NOT_FOUND => ("not-found", "Not found", "no such resource"),
        StatusCode::METHOD_NOT_ALLOWED => (
            "method-not-allowed",
            "Method not allowed",
            "this resource does not support that method",
        ),
        StatusCode::PAYLOAD_TOO_LARGE => (
            "body-too-large",
            "Request body too large",
            "the request body is larger than the server accepts",
        ),
        StatusCode::UNSUPPORTED_MEDIA_TYPE => (
            "unsupported-media-type",
            "Unsupported media type",
            "send application/json or multipart/form-data",
        ),
        StatusCode::REQUEST_TIMEOUT => ("timeout", "Request timeout", "the request took too long"),
        s if s.is_server_error() => ("internal", "Internal server error", "the server failed"),
        _ => ("bad-request", "Bad request", "the request was refused"),
    };
    let detail = if text.trim().is_empty() {
        default_detail.to_string()
    } else {
        text.trim().to_string()
    };
    let mut err = ApiError::new(status, kind, title, detail);
    if status == StatusCode::PAYLOAD_TOO_LARGE {
        err = err.with_field("(body)");
    }
    let mut out = err.into_response();
    // Keep headers such as Allow (405) from the original response.
    for (name, value) in parts.headers.iter() {
        if name != header::CONTENT_TYPE && name != header::CONTENT_LENGTH {
            out.headers_mut().insert(name.clone(), value.clone());
        }
    }
    out
}
