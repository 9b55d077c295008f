//! The HTTP API, versioned under `/v1`. Errors are JSON `{code, message, field}`. Every `/v1`
//! route but the OpenAPI document needs `Authorization: Bearer TOKEN`.

use crate::auth::Identity;
use crate::error::ServiceError;
use crate::events::JobEvent;
use crate::service::Service;
use axum::body::{Body, Bytes};
use axum::extract::{DefaultBodyLimit, Path, Query, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Extension, Json, Router};
use s2_proto::service::{AdminAction, ApiError, ErrorCode, JobState, Submission};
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
    ("get", "/metrics", "Prometheus metrics: jobs by state, queued jobs per owner, board utilisation and faults, per-phase time histograms", &[(200, "OpenMetrics text exposition")]),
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

/// The HTTP API of `service`, with authentication, the request time limit and body limits.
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
        Err(_) => error(ErrorCode::Timeout, format!("no answer within {REQUEST_TIMEOUT:?}"), None),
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
        return error(ErrorCode::Unauthorized, "missing `Authorization: Bearer TOKEN`", None);
    };
    match service.auth.identify(token) {
        Some(who) => {
            request.extensions_mut().insert(who);
            next.run(request).await
        }
        None => error(ErrorCode::Unauthorized, "unknown token", None),
    }
}

impl IntoResponse for ServiceError {
    fn into_response(self) -> Response {
        if let ServiceError::Store(error) = &self {
            tracing::error!(%error, "answering a request");
        }
        refusal(self.api())
    }
}

/// `error` answered with the HTTP status of its code.
fn refusal(error: ApiError) -> Response {
    let status = StatusCode::from_u16(error.code.http_status()).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR);
    (status, Json(error)).into_response()
}

fn error(code: ErrorCode, message: impl Into<String>, field: Option<String>) -> Response {
    refusal(ApiError { code, message: message.into(), field })
}

fn internal(e: impl std::fmt::Display) -> Response {
    error(ErrorCode::Internal, e.to_string(), None)
}

/// Run a request of the service (which reads or writes the store) off the runtime's threads.
async fn blocking<T: Send + 'static>(
    service: &Arc<Service>,
    request: impl FnOnce(&Service) -> Result<T, ServiceError> + Send + 'static,
) -> Result<T, Response> {
    let service = service.clone();
    match tokio::task::spawn_blocking(move || request(&service)).await {
        Ok(outcome) => outcome.map_err(IntoResponse::into_response),
        Err(e) => Err(internal(e)),
    }
}

/// A request's answer as JSON with `status`, or its refusal.
fn answer<T: serde::Serialize>(status: StatusCode, outcome: Result<T, Response>) -> Response {
    match outcome {
        Ok(value) => (status, Json(value)).into_response(),
        Err(refusal) => refusal,
    }
}

async fn submit(
    State(service): State<Arc<Service>>,
    Extension(who): Extension<Identity>,
    headers: HeaderMap,
    body: Body,
) -> Response {
    let body: Bytes = match axum::body::to_bytes(body, MAX_BODY).await {
        Ok(bytes) => bytes,
        Err(_) => return error(ErrorCode::TooLarge, format!("the request body is larger than {MAX_BODY} bytes"), None),
    };
    let postcard = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/x-postcard") || v.starts_with("application/postcard"));
    let submission: Submission = if postcard {
        match codec::from_postcard(&body) {
            Ok(s) => s,
            Err(e) => return error(ErrorCode::BadRequest, e.to_string(), None),
        }
    } else {
        let text = String::from_utf8_lossy(&body);
        match codec::from_json::<Submission>(&text) {
            Ok(s) => s,
            Err(e) => return error(ErrorCode::BadRequest, e.to_string(), None),
        }
    };
    answer(StatusCode::CREATED, blocking(&service, move |s| s.submit(&who, &submission)).await)
}

async fn status(
    State(service): State<Arc<Service>>,
    Extension(who): Extension<Identity>,
    Path(id): Path<String>,
) -> Response {
    answer(StatusCode::OK, blocking(&service, move |s| s.status(&who, &id)).await)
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
        Some(Err(s)) => return error(ErrorCode::BadRequest, format!("unknown state {s:?}"), Some("state".into())),
        Some(Ok(state)) => Some(state),
        None => None,
    };
    answer(StatusCode::OK, blocking(&service, move |s| s.list(&who, q.owner.as_deref(), state)).await)
}

async fn cancel(
    State(service): State<Arc<Service>>,
    Extension(who): Extension<Identity>,
    Path(id): Path<String>,
) -> Response {
    answer(StatusCode::OK, blocking(&service, move |s| s.cancel(&who, &id)).await)
}

async fn result(
    State(service): State<Arc<Service>>,
    Extension(who): Extension<Identity>,
    Path(id): Path<String>,
) -> Response {
    answer(StatusCode::OK, blocking(&service, move |s| s.result(&who, &id)).await)
}

async fn input(
    State(service): State<Arc<Service>>,
    Extension(who): Extension<Identity>,
    Path(id): Path<String>,
    body: Bytes,
) -> Response {
    let message = match codec::from_json::<s2_proto::live::LiveMessage>(&String::from_utf8_lossy(&body)) {
        Ok(message) => message,
        Err(e) => return error(ErrorCode::BadRequest, e.to_string(), None),
    };
    match blocking(&service, move |s| s.live_input(&who, &id, message)).await {
        Ok(()) => StatusCode::ACCEPTED.into_response(),
        Err(refusal) => refusal,
    }
}

async fn admin_state(State(service): State<Arc<Service>>, Extension(who): Extension<Identity>) -> Response {
    answer(StatusCode::OK, blocking(&service, move |s| s.admin(&who, AdminAction::State)).await)
}

async fn admin(
    State(service): State<Arc<Service>>,
    Extension(who): Extension<Identity>,
    Path(action): Path<String>,
) -> Response {
    match AdminAction::parse(&action).filter(|&a| a != AdminAction::State) {
        Some(action) => answer(StatusCode::OK, blocking(&service, move |s| s.admin(&who, action)).await),
        None => ServiceError::NoSuchAction(action).into_response(),
    }
}

#[derive(Deserialize)]
struct SpikesQuery {
    from_seq: Option<u64>,
}

/// How long a follower that missed a batch waits for the store to catch up before it looks
/// again (a live job's batches reach the store from a writer thread, just after they are sent).
const CATCH_UP: std::time::Duration = std::time::Duration::from_millis(10);

/// Stored batches from `from_seq`, then new ones as the job produces them, until it ends.
/// NDJSON by default (`StreamRecord::Batch` lines); `Accept: text/event-stream` gives SSE.
async fn spikes(
    State(service): State<Arc<Service>>,
    Extension(who): Extension<Identity>,
    Path(id): Path<String>,
    Query(q): Query<SpikesQuery>,
    headers: HeaderMap,
) -> Response {
    let (check_who, check_id) = (who.clone(), id.clone());
    if let Err(refusal) = blocking(&service, move |s| s.status(&check_who, &check_id)).await {
        return refusal;
    }
    let sse =
        headers.get(header::ACCEPT).and_then(|v| v.to_str().ok()).is_some_and(|v| v.contains("text/event-stream"));
    let (tx, rx) = tokio::sync::mpsc::channel::<Result<String, std::io::Error>>(64);
    tokio::spawn(follow(service, id, q.from_seq.unwrap_or(0), sse, tx));
    let stream = futures_util::stream::unfold(rx, |mut rx| async move { rx.recv().await.map(|item| (item, rx)) });
    let content_type = if sse { "text/event-stream" } else { "application/x-ndjson" };
    Response::builder()
        .header(header::CONTENT_TYPE, content_type)
        .body(Body::from_stream(stream))
        .unwrap_or_else(internal)
}

/// Send job `id`'s batches from `next` to `tx` until the job ends or the client goes: those in
/// the store first, then each from the job's events — reading the store again for any it
/// missed (it came late, or fell behind).
async fn follow(
    service: Arc<Service>,
    id: String,
    mut next: u64,
    sse: bool,
    tx: tokio::sync::mpsc::Sender<Result<String, std::io::Error>>,
) {
    let send = |batch: &s2_proto::SpikeBatch| {
        let line = codec::to_json(&StreamRecord::Batch(batch.clone()));
        if sse {
            format!("event: batch\ndata: {line}\n\n")
        } else {
            format!("{line}\n")
        }
    };
    // Subscribed before the first read of the store: no batch falls between the two.
    let mut subscription = service.events.subscribe(&id);
    loop {
        // Read the state first: batches stored before a terminal state are then all seen.
        let (reader, job) = (service.clone(), id.clone());
        let stored = tokio::task::spawn_blocking(move || {
            let state = reader.store.state(&job)?;
            Ok::<_, crate::store::StoreError>((state, reader.store.batches_from(&job, next)?))
        })
        .await;
        let (state, batches) = match stored {
            Ok(Ok((Some(state), batches))) => (state, batches),
            _ => return,
        };
        for batch in batches {
            if batch.seq < next {
                continue;
            }
            next = batch.seq + 1;
            if tx.send(Ok(send(&batch))).await.is_err() {
                return;
            }
        }
        if state.is_terminal() {
            return;
        }
        // New batches as they come; anything out of order sends the follower back to the store.
        loop {
            match subscription.receiver.recv().await {
                Ok(JobEvent::Batch(batch)) if batch.seq < next => {}
                Ok(JobEvent::Batch(batch)) if batch.seq == next => {
                    next += 1;
                    if tx.send(Ok(send(&batch))).await.is_err() {
                        return;
                    }
                }
                Ok(JobEvent::Batch(_)) => {
                    tokio::time::sleep(CATCH_UP).await;
                    break;
                }
                Ok(JobEvent::Status(status)) if status.state.is_terminal() => break,
                Ok(_) => {}
                Err(tokio::sync::broadcast::error::RecvError::Lagged(_)) => break,
                Err(tokio::sync::broadcast::error::RecvError::Closed) => break,
            }
        }
    }
}

async fn board(State(service): State<Arc<Service>>, Extension(_): Extension<Identity>) -> Response {
    let described = blocking(&service, |service| {
        let counts = service.store.counts(None)?;
        let count = |state| counts.get(&state).copied().unwrap_or(0);
        let running: usize =
            [JobState::Mapping, JobState::Loading, JobState::Running, JobState::Reading].into_iter().map(count).sum();
        use s2_proto::service::Target;
        let targets: Vec<&str> = [Target::Board, Target::Sim, Target::Any]
            .into_iter()
            .filter(|&t| service.serves(t))
            .map(Target::name)
            .collect();
        Ok(serde_json::json!({
            "service": service.name,
            "targets": targets,
            "chip": {"pes": s2_board::chip::PES_TOTAL, "user_pes": s2_board::chip::PES_USER, "sram_bytes_per_pe": s2_board::chip::SRAM_BYTES_PER_PE},
            "queued": count(JobState::Queued),
            "running": running,
            "runners": service.runners(),
            "admin": service.admin_state(),
        }))
    })
    .await;
    answer(StatusCode::OK, described)
}

async fn metrics(State(service): State<Arc<Service>>) -> Response {
    match blocking(&service, |s| s.metrics_text().map_err(ServiceError::from)).await {
        Ok(text) => ([(header::CONTENT_TYPE, crate::metrics::CONTENT_TYPE)], text).into_response(),
        Err(refusal) => refusal,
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
