//! The `/api/studies` handlers: a study is one base job spec and one varied field (the seed
//! paper's Fig. 3: one target from several heights). Creating one checks every child spec and
//! target before the one transaction that stores the study and enqueues its children, so the
//! workers share them like any jobs; reading one aggregates the children's states and, for
//! those that succeeded, a summary of their `result.json` (cached per artifact file: a finished
//! attempt's files never change); cancelling one cancels its unfinished children.

use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use axum::Json;
use axum::extract::{Path, Query, Request, State};
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use jobs::study::ChildResult;
use jobs::{ArtifactKind, JobSpec, JobState, StudyRecord, StudyRequest};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use utoipa::{IntoParams, ToSchema};

use crate::AppState;
use crate::api::{
    JobOut, idempotency_key, is_multipart, json_body, load_target, page_cursor, page_limit,
    read_multipart, spec_with_uploaded_target,
};
use crate::error::{ApiError, Problem};

/// Summaries of finished children's results, by result file (a finished attempt's files never
/// change, so an entry never goes stale).
#[derive(Clone, Default)]
pub struct ResultCache(Arc<Mutex<HashMap<PathBuf, Arc<ChildResult>>>>);

/// Entries kept before the cache starts over (each is a few tens of kB).
const RESULT_CACHE_ENTRIES: usize = 512;

impl ResultCache {
    fn get(&self, path: &PathBuf) -> Option<Arc<ChildResult>> {
        self.0.lock().ok()?.get(path).cloned()
    }

    fn put(&self, path: PathBuf, result: Arc<ChildResult>) {
        if let Ok(mut map) = self.0.lock() {
            if map.len() >= RESULT_CACHE_ENTRIES {
                map.clear();
            }
            map.insert(path, result);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Schemas

/// How many children are in each state.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct StudyCounts {
    /// Waiting for a worker.
    pub queued: usize,
    /// Being trained.
    pub running: usize,
    /// Finished with a result.
    pub succeeded: usize,
    /// Finished without one.
    pub failed: usize,
    /// Stopped by a cancel.
    pub cancelled: usize,
}

/// URLs of a study's resources.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct StudyLinks {
    /// This study.
    #[serde(rename = "self")]
    pub self_: String,
    /// Cancel it (POST).
    pub cancel: String,
    /// Its page in the browser app.
    pub page: String,
}

/// One child of a study: the value it prints with, its job, and its result once it succeeded.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct StudyChildOut {
    /// 0-based position (the order of the values).
    pub position: u32,
    /// The varied field's value.
    #[schema(value_type = serde_json::Value)]
    pub value: Value,
    /// The child job.
    pub job: JobOut,
    /// The delivered controller's metrics, deposit and curvatures; null until it succeeded.
    pub result: Option<ChildResult>,
    /// Why a succeeded child's result could not be read, if it could not.
    pub result_error: Option<String>,
}

/// A study with every child (`GET /api/studies/{id}`).
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct StudyOut {
    /// Study id.
    pub id: i64,
    /// Its label.
    pub name: Option<String>,
    /// The varied field (dotted path in the job spec).
    pub field: String,
    /// Its values, in order.
    #[schema(value_type = Vec<serde_json::Value>)]
    pub values: Vec<Value>,
    /// queued (no child started), running (any unfinished), succeeded (all), failed (all
    /// finished, any failed), cancelled (all finished, any cancelled, none failed).
    pub state: JobState,
    /// Children per state.
    pub counts: StudyCounts,
    /// A cancel was asked for.
    pub cancel_requested: bool,
    /// RFC 3339 UTC.
    pub created_at: String,
    /// The normalised base spec.
    #[schema(value_type = JobSpec)]
    pub spec: Value,
    /// The children, in order.
    pub children: Vec<StudyChildOut>,
    /// Related resources.
    pub links: StudyLinks,
}

/// A study in a list: its state without the children's records.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct StudyListItem {
    /// Study id.
    pub id: i64,
    /// Its label.
    pub name: Option<String>,
    /// The varied field.
    pub field: String,
    /// Its values, in order.
    #[schema(value_type = Vec<serde_json::Value>)]
    pub values: Vec<Value>,
    /// The children's job ids, in order.
    pub job_ids: Vec<i64>,
    /// As in a study.
    pub state: JobState,
    /// Children per state.
    pub counts: StudyCounts,
    /// RFC 3339 UTC.
    pub created_at: String,
    /// Related resources.
    pub links: StudyLinks,
}

/// One page of studies, newest first.
#[derive(Debug, Serialize, Deserialize, ToSchema)]
pub struct StudyPage {
    /// The studies.
    pub items: Vec<StudyListItem>,
    /// URL of the next page, or null on the last page.
    pub next: Option<String>,
}

/// The multipart form of `POST /api/studies`.
#[derive(ToSchema)]
#[allow(dead_code)] // documentation only: the handler reads the parts itself
pub struct StudyForm {
    /// The target file: SVG or CSV (header x_m,y_m or x_mm,y_mm).
    #[schema(value_type = String, format = Binary)]
    target: Vec<u8>,
    /// The base job spec as JSON, without `target` (it comes from the file).
    #[schema(value_type = Option<String>)]
    spec: Option<String>,
    /// The varied field and its values as JSON, e.g. {"nozzle.height_m": [0.02, 0.05]}.
    #[schema(value_type = String)]
    vary: String,
    /// A label.
    #[schema(value_type = Option<String>)]
    name: Option<String>,
}

/// Paging of `GET /api/studies`.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct StudyListParams {
    /// Page size, 1 to 100 (default 20).
    #[param(value_type = Option<u32>, minimum = 1, maximum = 100)]
    limit: Option<String>,
    /// The cursor from a previous page's `next`.
    #[param(value_type = Option<String>, pattern = "^s[0-9]+$")]
    after: Option<String>,
}

fn links(id: i64) -> StudyLinks {
    StudyLinks {
        self_: format!("/api/studies/{id}"),
        cancel: format!("/api/studies/{id}/cancel"),
        page: format!("/#/studies/{id}"),
    }
}

fn counts(study: &StudyRecord) -> StudyCounts {
    let n = |s: JobState| study.children.iter().filter(|c| c.job.state == s).count();
    StudyCounts {
        queued: n(JobState::Queued),
        running: n(JobState::Running),
        succeeded: n(JobState::Succeeded),
        failed: n(JobState::Failed),
        cancelled: n(JobState::Cancelled),
    }
}

fn parse_study_id(raw: &str) -> Result<i64, ApiError> {
    raw.parse::<i64>()
        .map_err(|_| ApiError::study_not_found(format!("{raw:?} (ids are integers)")))
}

/// The summary of a succeeded child's result (from the cache, or read and summarised now).
async fn child_result(
    state: &AppState,
    job: &jobs::JobRecord,
) -> Result<Option<Arc<ChildResult>>, String> {
    if job.state != JobState::Succeeded {
        return Ok(None);
    }
    let artifact = state
        .queue
        .latest_artifact(job.id, ArtifactKind::Result)
        .await
        .map_err(|e| e.to_string())?
        .ok_or("the job recorded no result.json")?;
    let path = std::path::PathBuf::from(&artifact.path);
    if let Some(hit) = state.study_results.get(&path) {
        return Ok(Some(hit));
    }
    let height_m = job.spec.pointer("/nozzle/height_m").and_then(Value::as_f64);
    let spec = job.spec.clone();
    let bytes = state
        .store
        .read(&path)
        .await
        .map_err(|e| format!("reading result.json: {e}"))?;
    let summary = tokio::task::spawn_blocking(move || -> Result<ChildResult, String> {
        let value: Value =
            serde_json::from_slice(&bytes).map_err(|e| format!("result.json: {e}"))?;
        // The target in its own frame, as the worker loaded it, so the drawings read as the
        // user gave them; without it they stay in the simulator's frame.
        let own = JobSpec::from_value(spec)
            .ok()
            .and_then(|s| load_target(&s.target, &s.fit, &s.machine).ok())
            .map(|t| t.curve.points_m);
        ChildResult::from_result(&value, height_m, own.as_deref()).map_err(|e| e.to_string())
    })
    .await
    .map_err(|e| e.to_string())??;
    let summary = Arc::new(summary);
    state.study_results.put(path, summary.clone());
    Ok(Some(summary))
}

async fn study_out(state: &AppState, study: StudyRecord) -> StudyOut {
    let mut children = Vec::with_capacity(study.children.len());
    for child in &study.children {
        let (result, result_error) = match child_result(state, &child.job).await {
            Ok(r) => (r.map(|r| (*r).clone()), None),
            Err(e) => {
                tracing::warn!(job = child.job.id, error = %e, "study child result unreadable");
                (None, Some(e))
            }
        };
        children.push(StudyChildOut {
            position: child.position,
            value: child.value.clone(),
            job: JobOut::from(child.job.clone()),
            result,
            result_error,
        });
    }
    StudyOut {
        id: study.id,
        name: study.name.clone(),
        field: study.field.clone(),
        values: study.children.iter().map(|c| c.value.clone()).collect(),
        state: study.state(),
        counts: counts(&study),
        cancel_requested: study.cancel_requested,
        created_at: study.created_at.clone(),
        spec: study.spec.clone(),
        children,
        links: links(study.id),
    }
}

async fn study_or_404(state: &AppState, id: i64) -> Result<StudyRecord, ApiError> {
    state
        .queue
        .study(id)
        .await?
        .ok_or_else(|| ApiError::study_not_found(id))
}

// ---------------------------------------------------------------------------------------------
// Handlers

/// The request of a multipart upload: the target file goes into `spec.target`.
async fn request_from_multipart(req: Request) -> Result<StudyRequest, ApiError> {
    let up = read_multipart(req).await?;
    if let Some(extra) = up
        .fields
        .keys()
        .find(|k| !matches!(k.as_str(), "spec" | "vary" | "name"))
    {
        return Err(ApiError::invalid(
            extra.clone(),
            "unknown part: send `target` (file), `spec` (JSON), `vary` (JSON) and `name`",
        ));
    }
    let spec = spec_with_uploaded_target(&up)?;
    let vary = up
        .fields
        .get("vary")
        .ok_or_else(|| {
            ApiError::invalid(
                "vary",
                "the multipart body needs a `vary` part: {\"FIELD\": [values]}",
            )
        })
        .and_then(|text| {
            serde_json::from_str::<serde_json::Map<String, Value>>(text).map_err(|e| {
                ApiError::invalid("vary", format!("must be a JSON object of one field: {e}"))
            })
        })?;
    Ok(StudyRequest {
        name: up.fields.get("name").cloned(),
        spec,
        vary,
    })
}

/// Loads a spec's target as a worker will; a refusal names the field under `prefix`.
fn check_target(spec: &JobSpec, at: impl Fn(&str) -> String) -> Result<(), ApiError> {
    load_target(&spec.target, &spec.fit, &spec.machine).map_err(|mut e| {
        let field = e.field.clone().unwrap_or_else(|| "target".into());
        e.field = Some(at(&field));
        e
    })?;
    Ok(())
}

/// Create a study: one child job per value of the varied field, all queued at once (JSON
/// {`name`, `spec`, `vary`}, or multipart with a `target` file and `spec`, `vary`, `name`
/// parts). A repeated `Idempotency-Key` with the same request returns the first study (200).
#[utoipa::path(
    post,
    path = "/api/studies",
    tag = "studies",
    params(("Idempotency-Key" = Option<String>, Header, description = "Retry-safe creation: the same key returns the same study")),
    request_body(
        description = "{name, spec, vary}: a base job spec and exactly one field with 2 to 24 values; or multipart/form-data with a `target` file and `spec`, `vary`, `name` parts",
        content((StudyRequest = "application/json"), (StudyForm = "multipart/form-data"))
    ),
    responses(
        (status = 201, description = "Created: the study and its queued children", body = StudyOut, headers(("Location" = String, description = "URL of the study"))),
        (status = 200, description = "An earlier study with the same Idempotency-Key", body = StudyOut),
        (status = 400, description = "Malformed body", body = Problem, content_type = "application/problem+json"),
        (status = 401, description = "Token required", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Idempotency-Key reused with another request", body = Problem, content_type = "application/problem+json"),
        (status = 413, description = "Body too large", body = Problem, content_type = "application/problem+json"),
        (status = 415, description = "Unsupported media type", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Invalid name, base spec (`spec.…`), varied field (`vary`) or value (`vary.FIELD[i]`)", body = Problem, content_type = "application/problem+json"),
    ),
    security((), ("bearer" = []))
)]
pub async fn create_study(
    State(state): State<AppState>,
    req: Request,
) -> Result<Response, ApiError> {
    let headers = req.headers().clone();
    let key = idempotency_key(&headers)?;
    let request: StudyRequest = if is_multipart(&headers) {
        request_from_multipart(req).await?
    } else {
        json_body(req).await?
    };
    let plan = request.plan()?;
    check_target(&plan.base, |f| format!("spec.{f}"))?;
    for (i, child) in plan.children.iter().enumerate() {
        if child.fit != plan.base.fit || child.machine != plan.base.machine {
            check_target(child, |f| format!("vary.{}[{i}] ({f})", plan.field))?;
        }
    }
    let created = state
        .queue
        .create_study(jobs::NewStudy {
            name: plan.name,
            field: plan.field,
            base: plan.base,
            children: plan.values.into_iter().zip(plan.children).collect(),
            idempotency_key: key,
        })
        .await?;
    let study = study_or_404(&state, created.id).await?;
    if created.created {
        metrics::counter!("ropetrick_jobs_created_total").increment(study.children.len() as u64);
    }
    let status = if created.created {
        StatusCode::CREATED
    } else {
        StatusCode::OK
    };
    let mut resp = (status, Json(study_out(&state, study).await)).into_response();
    resp.headers_mut().insert(
        header::LOCATION,
        HeaderValue::from_str(&format!("/api/studies/{}", created.id))
            .map_err(ApiError::internal)?,
    );
    Ok(resp)
}

/// List studies, newest first, with a cursor (`next`).
#[utoipa::path(
    get,
    path = "/api/studies",
    tag = "studies",
    params(StudyListParams),
    responses(
        (status = 200, description = "A page of studies", body = StudyPage),
        (status = 400, description = "Malformed query string", body = Problem, content_type = "application/problem+json"),
        (status = 422, description = "Bad limit or cursor", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn list_studies(
    State(state): State<AppState>,
    Query(params): Query<StudyListParams>,
) -> Result<Json<StudyPage>, ApiError> {
    let limit = page_limit(params.limit.as_deref())?;
    let before_id = page_cursor(params.after.as_deref(), 's')?;
    let rows = state.queue.studies(before_id, limit + 1).await?;
    let has_more = rows.len() > limit as usize;
    let items: Vec<StudyListItem> = rows
        .into_iter()
        .take(limit as usize)
        .map(|s| StudyListItem {
            id: s.id,
            name: s.name.clone(),
            field: s.field.clone(),
            values: s.children.iter().map(|c| c.value.clone()).collect(),
            job_ids: s.children.iter().map(|c| c.job.id).collect(),
            state: s.state(),
            counts: counts(&s),
            created_at: s.created_at.clone(),
            links: links(s.id),
        })
        .collect();
    let next = (has_more && !items.is_empty()).then(|| {
        let last = items.last().map_or(0, |s| s.id);
        format!("/api/studies?limit={limit}&after=s{last}")
    });
    Ok(Json(StudyPage { items, next }))
}

/// One study: its children's jobs and, for each that succeeded, the delivered controller's
/// metrics (ε, v*, print time, ...), deposit and aligned curvatures.
#[utoipa::path(
    get,
    path = "/api/studies/{id}",
    tag = "studies",
    params(("id" = i64, Path, description = "Study id")),
    responses(
        (status = 200, description = "The study", body = StudyOut),
        (status = 404, description = "Unknown study", body = Problem, content_type = "application/problem+json"),
    )
)]
pub async fn get_study(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Json<StudyOut>, ApiError> {
    let id = parse_study_id(&id)?;
    let study = study_or_404(&state, id).await?;
    Ok(Json(study_out(&state, study).await))
}

/// Cancel a study: its queued children are cancelled at once, its running ones stop after
/// their current step. 200 when nothing is left running, 202 while some child is stopping.
#[utoipa::path(
    post,
    path = "/api/studies/{id}/cancel",
    tag = "studies",
    params(("id" = i64, Path, description = "Study id")),
    responses(
        (status = 200, description = "Every unfinished child is cancelled", body = StudyOut),
        (status = 202, description = "Cancel requested; running children stop between steps", body = StudyOut),
        (status = 401, description = "Token required", body = Problem, content_type = "application/problem+json"),
        (status = 404, description = "Unknown study", body = Problem, content_type = "application/problem+json"),
        (status = 409, description = "Every child has already finished", body = Problem, content_type = "application/problem+json"),
    ),
    security((), ("bearer" = []))
)]
pub async fn cancel_study(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let id = parse_study_id(&id)?;
    let done = state.queue.cancel_study(id).await?;
    let study = study_or_404(&state, id).await?;
    let status = if done.stopping == 0 {
        StatusCode::OK
    } else {
        StatusCode::ACCEPTED
    };
    Ok((status, Json(study_out(&state, study).await)).into_response())
}
