//! The HTTP API, versioned under `/v1`. Errors are JSON `{code, message, field}`. Every `/v1`
//! route but the OpenAPI document needs `Authorization: Bearer TOKEN`.

use crate::auth::Identity;
use crate::service::{AdminAction, Service, ServiceError};
use axum::body::{Body, Bytes};
use axum::extract::{DefaultBodyLimit, Path, Query, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Extension, Json, Router};
use s2_proto::service::{ApiError, JobState, Submission};
use s2_proto::{codec, StreamRecord};
use serde::Deserialize;
use std::sync::Arc;

/// Largest accepted request body.
pub const MAX_BODY: usize = 16 << 20;

/// Requests other than spike streams get this long.
pub const REQUEST_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(30);

/// Method, path, summary, and the answers (status, description) a route can give.
pub type Route = (&'static str, &'static str, &'static str, &'static [(u16, &'static str)]);

/// Every route: method, path, summary, and the answers it can give. The OpenAPI document is
/// generated from this table, and a test checks that the router serves each entry.
pub const API: &[Route] = &[
    ("get", "/healthz", "Liveness probe", &[(200, "ok")]),
    ("get", "/metrics", "Prometheus metrics: jobs by state, queued jobs per owner, board utilisation and faults, per-phase time histograms", &[(200, "text exposition format")]),
    ("get", "/v1/openapi.json", "This document", &[(200, "OpenAPI 3.1")]),
    ("get", "/v1/board", "The service: targets it runs, chip limits, queue, admin state", &[(200, "service description"), (401, "ApiError: unauthorized")]),
    ("post", "/v1/jobs", "Submit a job: a Submission as JSON, or postcard with content-type application/x-postcard; the owner is the token's user (admins may name another)", &[(201, "JobStatus, durable"), (400, "ApiError: invalid_job (with field), wrong_target, bad_request"), (401, "ApiError: unauthorized"), (413, "ApiError: too_large"), (429, "ApiError: quota_exceeded (field: the quota)"), (503, "ApiError: draining")]),
    ("get", "/v1/jobs", "The caller's jobs (an admin's: everyone's), oldest first; filters ?owner= (admins) and ?state=", &[(200, "JobStatus[]"), (400, "ApiError: unknown state"), (401, "ApiError: unauthorized")]),
    ("get", "/v1/jobs/{id}", "A job's state, reason, attempts and history", &[(200, "JobStatus"), (401, "ApiError: unauthorized"), (404, "ApiError: not_found (also for another user's job)")]),
    ("delete", "/v1/jobs/{id}", "Cancel a queued or running job", &[(200, "JobStatus"), (401, "ApiError: unauthorized"), (404, "ApiError: not_found"), (409, "ApiError: already_ended")]),
    ("get", "/v1/jobs/{id}/spikes", "Spike batches from ?from_seq=, stored then live, until the job ends: NDJSON StreamRecord::Batch lines, or SSE with Accept: text/event-stream", &[(200, "stream"), (401, "ApiError: unauthorized"), (404, "ApiError: not_found")]),
    ("get", "/v1/jobs/{id}/result", "A completed job's RunResult", &[(200, "RunResult"), (401, "ApiError: unauthorized"), (404, "ApiError: not_found"), (409, "ApiError: not_completed")]),
    ("post", "/v1/jobs/{id}/input", "Send a LiveMessage (JSON) to a queued or running live job (kept for its start while it waits); it also renews the lease", &[(202, "accepted"), (400, "ApiError: bad_request"), (401, "ApiError: unauthorized"), (404, "ApiError: not_found"), (409, "ApiError: not_live")]),
    ("get", "/v1/admin", "Admin: whether the queue is paused or draining and the board quarantined", &[(200, "AdminState"), (401, "ApiError: unauthorized"), (403, "ApiError: forbidden")]),
    ("post", "/v1/admin/pause", "Admin: workers take no new jobs", &[(200, "AdminState"), (401, "ApiError: unauthorized"), (403, "ApiError: forbidden")]),
    ("post", "/v1/admin/resume", "Admin: undo pause and drain", &[(200, "AdminState"), (401, "ApiError: unauthorized"), (403, "ApiError: forbidden")]),
    ("post", "/v1/admin/drain", "Admin: refuse new submissions (503 draining); queued jobs still run", &[(200, "AdminState"), (401, "ApiError: unauthorized"), (403, "ApiError: forbidden")]),
    ("post", "/v1/admin/quarantine", "Admin: take the board out of service; target any goes to the CPU twin", &[(200, "AdminState"), (401, "ApiError: unauthorized"), (403, "ApiError: forbidden")]),
    ("post", "/v1/admin/release", "Admin: put a quarantined board back in service", &[(200, "AdminState"), (401, "ApiError: unauthorized"), (403, "ApiError: forbidden")]),
];

/// The OpenAPI document of [`API`].
pub fn openapi() -> serde_json::Value {
    let mut paths = serde_json::Map::new();
    for (method, path, summary, answers) in API {
        let responses: serde_json::Map<String, serde_json::Value> =
            answers.iter().map(|(code, what)| (code.to_string(), serde_json::json!({ "description": what }))).collect();
        let parameters: Vec<serde_json::Value> = path
            .contains("{id}")
            .then(|| serde_json::json!({"name": "id", "in": "path", "required": true, "schema": {"type": "string"}}))
            .into_iter()
            .collect();
        let entry = paths.entry(path.to_string()).or_insert_with(|| serde_json::json!({}));
        entry[*method] = serde_json::json!({ "summary": summary, "parameters": parameters, "responses": responses });
    }
    serde_json::json!({
        "openapi": "3.1.0",
        "info": { "title": "s2gate job service", "version": env!("CARGO_PKG_VERSION") },
        "paths": paths,
        "components": {"securitySchemes": {"bearer": {"type": "http", "scheme": "bearer"}}},
        "security": [{"bearer": []}],
    })
}

pub fn router(service: Arc<Service>) -> Router {
    Router::new()
        .route("/healthz", get(|| async { "ok\n" }))
        .route("/metrics", get(metrics))
        .route("/v1/openapi.json", get(|| async { Json(openapi()) }))
        .route("/v1/board", get(board))
        .route("/v1/jobs", get(list).post(submit))
        .route("/v1/jobs/{id}", get(status).delete(cancel))
        .route("/v1/jobs/{id}/spikes", get(spikes))
        .route("/v1/jobs/{id}/result", get(result))
        .route("/v1/jobs/{id}/input", post(input))
        .route("/v1/admin", get(admin_state))
        .route("/v1/admin/{action}", post(admin))
        .layer(axum::middleware::from_fn_with_state(service.clone(), authenticate))
        .layer(axum::middleware::from_fn(time_limit))
        .layer(DefaultBodyLimit::disable())
        .with_state(service)
}

/// Bound every request but the spike streams, which last as long as their job.
async fn time_limit(request: axum::extract::Request, next: axum::middleware::Next) -> Response {
    if request.uri().path().ends_with("/spikes") {
        return next.run(request).await;
    }
    match tokio::time::timeout(REQUEST_TIMEOUT, next.run(request)).await {
        Ok(response) => response,
        Err(_) => error(StatusCode::REQUEST_TIMEOUT, "timeout", format!("no answer within {REQUEST_TIMEOUT:?}"), None),
    }
}

/// Put the caller's [`Identity`] into the request, or answer 401. The probe, the metrics and
/// the OpenAPI document are open.
async fn authenticate(
    State(service): State<Arc<Service>>,
    mut request: axum::extract::Request,
    next: axum::middleware::Next,
) -> Response {
    let path = request.uri().path();
    if !path.starts_with("/v1/") || path == "/v1/openapi.json" {
        return next.run(request).await;
    }
    let token = request
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer ").or_else(|| v.strip_prefix("bearer ")));
    let Some(token) = token else {
        return error(StatusCode::UNAUTHORIZED, "unauthorized", "missing `Authorization: Bearer TOKEN`", None);
    };
    match service.auth.identify(token) {
        Some(who) => {
            request.extensions_mut().insert(who);
            next.run(request).await
        }
        None => error(StatusCode::UNAUTHORIZED, "unauthorized", "unknown token", None),
    }
}

/// The HTTP status of an API error code.
fn status_of(code: &str) -> StatusCode {
    match code {
        "invalid_job" | "wrong_target" | "bad_request" => StatusCode::BAD_REQUEST,
        "unauthorized" => StatusCode::UNAUTHORIZED,
        "forbidden" => StatusCode::FORBIDDEN,
        "not_found" => StatusCode::NOT_FOUND,
        "already_ended" | "not_completed" | "not_live" => StatusCode::CONFLICT,
        "quota_exceeded" => StatusCode::TOO_MANY_REQUESTS,
        "draining" => StatusCode::SERVICE_UNAVAILABLE,
        _ => StatusCode::INTERNAL_SERVER_ERROR,
    }
}

fn refused(e: ServiceError) -> Response {
    let api = e.api();
    (status_of(&api.code), Json(api)).into_response()
}

fn answer<T: serde::Serialize>(outcome: Result<T, ServiceError>) -> Response {
    match outcome {
        Ok(value) => Json(value).into_response(),
        Err(e) => refused(e),
    }
}

fn error(status: StatusCode, code: &str, message: impl Into<String>, field: Option<String>) -> Response {
    (status, Json(ApiError { code: code.into(), message: message.into(), field })).into_response()
}

fn internal(e: impl std::fmt::Display) -> Response {
    error(StatusCode::INTERNAL_SERVER_ERROR, "internal", e.to_string(), None)
}

async fn submit(
    State(service): State<Arc<Service>>,
    Extension(who): Extension<Identity>,
    headers: HeaderMap,
    body: Body,
) -> Response {
    let body: Bytes = match axum::body::to_bytes(body, MAX_BODY).await {
        Ok(bytes) => bytes,
        Err(_) => {
            return error(
                StatusCode::PAYLOAD_TOO_LARGE,
                "too_large",
                format!("the request body is larger than {MAX_BODY} bytes"),
                None,
            )
        }
    };
    let postcard = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/x-postcard") || v.starts_with("application/postcard"));
    let submission: Submission = if postcard {
        match codec::from_postcard(&body) {
            Ok(s) => s,
            Err(e) => return error(StatusCode::BAD_REQUEST, "bad_request", e.to_string(), None),
        }
    } else {
        let text = String::from_utf8_lossy(&body);
        match codec::from_json::<Submission>(&text) {
            Ok(s) => s,
            Err(e) => return error(StatusCode::BAD_REQUEST, "bad_request", e.to_string(), None),
        }
    };
    match tokio::task::spawn_blocking(move || service.submit(&who, &submission)).await {
        Ok(Ok(status)) => (StatusCode::CREATED, Json(status)).into_response(),
        Ok(Err(e)) => refused(e),
        Err(e) => internal(e),
    }
}

async fn status(
    State(service): State<Arc<Service>>,
    Extension(who): Extension<Identity>,
    Path(id): Path<String>,
) -> Response {
    answer(service.status(&who, &id))
}

#[derive(Deserialize)]
struct ListQuery {
    owner: Option<String>,
    state: Option<String>,
}

async fn list(
    State(service): State<Arc<Service>>,
    Extension(who): Extension<Identity>,
    Query(q): Query<ListQuery>,
) -> Response {
    let state = match q.state.as_deref().map(|s| JobState::parse(s).ok_or(s)) {
        Some(Err(s)) => {
            return error(StatusCode::BAD_REQUEST, "bad_request", format!("unknown state {s:?}"), Some("state".into()))
        }
        Some(Ok(state)) => Some(state),
        None => None,
    };
    match service.list(&who, q.owner.as_deref(), state) {
        Ok(jobs) => Json(jobs).into_response(),
        Err(e) => internal(e),
    }
}

async fn cancel(
    State(service): State<Arc<Service>>,
    Extension(who): Extension<Identity>,
    Path(id): Path<String>,
) -> Response {
    answer(service.cancel(&who, &id))
}

async fn result(
    State(service): State<Arc<Service>>,
    Extension(who): Extension<Identity>,
    Path(id): Path<String>,
) -> Response {
    answer(service.result(&who, &id))
}

async fn input(
    State(service): State<Arc<Service>>,
    Extension(who): Extension<Identity>,
    Path(id): Path<String>,
    body: Bytes,
) -> Response {
    let message = match codec::from_json::<s2_proto::live::LiveMessage>(&String::from_utf8_lossy(&body)) {
        Ok(message) => message,
        Err(e) => return error(StatusCode::BAD_REQUEST, "bad_request", e.to_string(), None),
    };
    match service.live_input(&who, &id, message) {
        Ok(()) => StatusCode::ACCEPTED.into_response(),
        Err(e) => refused(e),
    }
}

async fn admin_state(State(service): State<Arc<Service>>, Extension(who): Extension<Identity>) -> Response {
    answer(service.admin(&who, AdminAction::State))
}

async fn admin(
    State(service): State<Arc<Service>>,
    Extension(who): Extension<Identity>,
    Path(action): Path<String>,
) -> Response {
    match AdminAction::parse(&action).filter(|&a| a != AdminAction::State) {
        Some(action) => answer(service.admin(&who, action)),
        None => error(StatusCode::NOT_FOUND, "not_found", format!("no admin action {action:?}"), None),
    }
}

#[derive(Deserialize)]
struct SpikesQuery {
    from_seq: Option<u64>,
}

/// Stored batches from `from_seq`, then new ones as the job produces them, until it ends.
/// NDJSON by default (`StreamRecord::Batch` lines); `Accept: text/event-stream` gives SSE.
async fn spikes(
    State(service): State<Arc<Service>>,
    Extension(who): Extension<Identity>,
    Path(id): Path<String>,
    Query(q): Query<SpikesQuery>,
    headers: HeaderMap,
) -> Response {
    if let Err(e) = service.status(&who, &id) {
        return refused(e);
    }
    let sse =
        headers.get(header::ACCEPT).and_then(|v| v.to_str().ok()).is_some_and(|v| v.contains("text/event-stream"));
    let (tx, rx) = tokio::sync::mpsc::channel::<Result<String, std::io::Error>>(64);
    let mut changes = service.changes.subscribe();
    tokio::spawn(async move {
        let mut next = q.from_seq.unwrap_or(0);
        loop {
            // Read the state first: batches stored before a terminal state are then all seen.
            let state = service.store.state(&id);
            let batches = service.store.batches_from(&id, next);
            let (state, batches) = match (state, batches) {
                (Ok(Some(state)), Ok(batches)) => (state, batches),
                _ => break,
            };
            for batch in batches {
                next = batch.seq + 1;
                let line = codec::to_json(&StreamRecord::Batch(batch));
                let chunk = if sse { format!("event: batch\ndata: {line}\n\n") } else { format!("{line}\n") };
                if tx.send(Ok(chunk)).await.is_err() {
                    return;
                }
            }
            if state.is_terminal() {
                break;
            }
            if changes.changed().await.is_err() {
                break;
            }
        }
    });
    let stream = futures_util::stream::unfold(rx, |mut rx| async move { rx.recv().await.map(|item| (item, rx)) });
    let content_type = if sse { "text/event-stream" } else { "application/x-ndjson" };
    Response::builder()
        .header(header::CONTENT_TYPE, content_type)
        .body(Body::from_stream(stream))
        .unwrap_or_else(internal)
}

async fn board(State(service): State<Arc<Service>>, Extension(_): Extension<Identity>) -> Response {
    let counts = service.store.counts(None).unwrap_or_default();
    let count = |state| counts.get(&state).copied().unwrap_or(0);
    let running: usize =
        [JobState::Mapping, JobState::Loading, JobState::Running, JobState::Reading].into_iter().map(count).sum();
    use s2_proto::service::Target;
    let targets: Vec<&str> = [Target::Board, Target::Sim, Target::Any]
        .into_iter()
        .filter(|&t| service.serves(t))
        .map(Target::name)
        .collect();
    Json(serde_json::json!({
        "service": service.name,
        "targets": targets,
        "chip": {"pes": s2_board::chip::PES_TOTAL, "user_pes": s2_board::chip::PES_USER, "sram_bytes_per_pe": s2_board::chip::SRAM_BYTES_PER_PE},
        "queued": count(JobState::Queued),
        "running": running,
        "runners": service.runners(),
        "admin": service.admin_state(),
    }))
    .into_response()
}

async fn metrics(State(service): State<Arc<Service>>) -> Response {
    match crate::metrics::render(&service) {
        Ok(text) => ([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], text).into_response(),
        Err(e) => internal(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn openapi_lists_every_route_of_the_table() {
        let doc = openapi();
        for (method, path, _, _) in API {
            assert!(doc["paths"][*path][*method].is_object(), "{method} {path}");
        }
    }
}
