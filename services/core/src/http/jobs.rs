//! Jobs: submission, listing, status, cancellation, results and live input.

use super::admission::HttpLimits;
use super::line::Line;
use super::{
    accepts, answer, bad_query, blocking, error, internal, read_body, received, results, undecodable, Caller, JobId,
    On, MAX_BODY, MAX_INPUT_BODY,
};
use crate::service::Service;
use axum::body::Body;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use axum::http::{header, HeaderMap, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::Extension;
use s2_proto::live::LiveMessage;
use s2_proto::mapping::{MapRequest, MappingReport};
use s2_proto::service::{ApiError, ErrorCode, JobState, JobStatus, Submission};
use s2_proto::{codec, Job, RunResult, StreamRecord};
use serde::de::DeserializeOwned;
use serde::Deserialize;
use std::sync::Arc;

/// Submit a job.
///
/// A `Submission` as JSON, or as postcard with `Content-Type: application/x-postcard`. The owner
/// is the token's user (admins may name another). The answer comes once the job is on disk. With
/// an `Idempotency-Key` header (or the submission's `idempotency_key`), a retry of a submission
/// whose answer was lost is answered with the job it made, not run again.
#[utoipa::path(post, path = "/v1/jobs", tag = "jobs",
    params(("Idempotency-Key" = Option<String>, Header, description = "Up to 128 bytes of visible ASCII: the same key again is answered with the job it made (409 `idempotency_conflict` if with another job)")),
    request_body(content(
        (Submission = "application/json"),
        (Submission = "application/x-postcard"),
    )),
    responses(
        (status = 201, description = "The job, queued and durable (or, for a key used before, the job it made)", body = JobStatus),
        (status = 400, description = "invalid_job (`field` names the first bad field), wrong_target or bad_request", body = ApiError),
        (status = 404, description = "not_found: no session of the caller's by the `session` named (`field`: session)", body = ApiError),
        (status = 409, description = "idempotency_conflict: the key was used with another job; already_ended: the `session` named has closed or is closing (`field`: session)", body = ApiError),
        (status = 403, description = "forbidden: a priority beyond what users may give (`field`: priority)", body = ApiError),
        (status = 413, description = "too_large: the body is over 16 MiB", body = ApiError),
        (status = 429, description = "quota_exceeded (`field` names the quota)", body = ApiError),
        (status = 503, description = "draining: the service takes no new jobs", body = ApiError),
    ))]
pub(super) async fn submit(
    State(service): State<Arc<Service>>,
    Extension(who): Caller,
    headers: HeaderMap,
    body: Body,
) -> Response {
    let mut submission: Submission = match decoded(&headers, body).await {
        Ok(submission) => submission,
        Err(refusal) => return refusal,
    };
    if let Some(key) = headers.get("idempotency-key") {
        let field = Some("idempotency_key".to_string());
        let Ok(key) = key.to_str() else {
            return error(ErrorCode::BadRequest, "the Idempotency-Key header is not visible ASCII", field);
        };
        match &submission.idempotency_key {
            Some(given) if given != key => {
                let message = "the Idempotency-Key header and the submission's idempotency_key differ";
                return error(ErrorCode::BadRequest, message, field);
            }
            _ => submission.idempotency_key = Some(key.to_string()),
        }
    }
    answer(StatusCode::CREATED, blocking(&service, move |s| s.submit(&who, &submission)).await)
}

/// A request body of at most [`MAX_BODY`] bytes: JSON, or postcard with `Content-Type:
/// application/x-postcard`.
pub(super) async fn decoded<T: DeserializeOwned>(headers: &HeaderMap, body: Body) -> Result<T, Response> {
    let body = read_body(body, MAX_BODY).await?;
    let postcard = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/x-postcard") || v.starts_with("application/postcard"));
    let decoded =
        if postcard { codec::from_postcard(&body) } else { codec::from_json(&String::from_utf8_lossy(&body)) };
    decoded.map_err(|e| undecodable(&e))
}

/// Map a job onto a board without running it.
///
/// A `MapRequest` as JSON, or as postcard with `Content-Type: application/x-postcard`: the job
/// (validated as at submission) and the board's kind (by default this service's board). The
/// answer says where the job's populations would sit and what memory they would take; a job
/// that does not fit is refused naming the population that does not. Nothing is stored or run.
#[utoipa::path(post, path = "/v1/map", tag = "jobs",
    request_body(content(
        (MapRequest = "application/json"),
        (MapRequest = "application/x-postcard"),
    )),
    responses(
        (status = 200, description = "Where the job would sit", body = MappingReport),
        (status = 400, description = "invalid_job (`field` names the first bad field) or bad_request (`field`: board, for an unknown board or none on a service without one)", body = ApiError),
        (status = 413, description = "too_large: the body is over 16 MiB", body = ApiError),
        (status = 422, description = "does_not_fit: the job does not fit the board; `field` names the population that does not, where one does not", body = ApiError),
        (status = 429, description = "quota_exceeded: the caller has a mapping running or waiting already (`field`: max_maps_per_user)", body = ApiError),
    ))]
pub(super) async fn map(
    State(service): State<Arc<Service>>,
    Extension(who): Caller,
    headers: HeaderMap,
    body: Body,
) -> Response {
    let request: MapRequest = match decoded(&headers, body).await {
        Ok(request) => request,
        Err(refusal) => return refusal,
    };
    // A mapping uses the service's CPU (up to the limits of a job): one at a time, one of each
    // user in the line.
    static MAPPINGS: Line = Line::new();
    let Some(turn) = MAPPINGS.join(&who.user).await else {
        let message = "you have a mapping running or waiting here already: one at a time per user";
        return error(ErrorCode::QuotaExceeded, message, Some("max_maps_per_user".into()));
    };
    let mapped = blocking(&service, move |s| {
        let mapped = s.map(&request);
        drop(turn);
        mapped
    });
    answer(StatusCode::OK, mapped.await)
}

/// The filters of a job listing.
#[derive(Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub(super) struct ListQuery {
    /// Only this owner's jobs (admins; others see only their own).
    owner: Option<String>,
    /// Only jobs in this state, e.g. `queued`.
    #[param(value_type = Option<JobState>)]
    state: Option<String>,
}

/// The caller's jobs (an admin's: everyone's), oldest first.
#[utoipa::path(get, path = "/v1/jobs", tag = "jobs", params(ListQuery),
    responses(
        (status = 200, description = "The jobs", body = [JobStatus]),
        (status = 400, description = "bad_request: an unknown state", body = ApiError),
    ))]
pub(super) async fn list(
    State(service): State<Arc<Service>>,
    Extension(who): Caller,
    q: Result<Query<ListQuery>, QueryRejection>,
) -> Response {
    let Query(q) = match q {
        Ok(q) => q,
        Err(rejection) => return bad_query(rejection),
    };
    let state = match q.state.as_deref().map(|s| JobState::parse(s).ok_or(s)) {
        Some(Err(s)) => return error(ErrorCode::BadRequest, format!("unknown state {s:?}"), Some("state".into())),
        Some(Ok(state)) => Some(state),
        None => None,
    };
    answer(StatusCode::OK, blocking(&service, move |s| s.list(&who, q.owner.as_deref(), state)).await)
}

/// A job's state, reason, attempts and history.
#[utoipa::path(get, path = "/v1/jobs/{id}", tag = "jobs", params(("id" = String, Path, description = "The job's id")),
    responses(
        (status = 200, description = "The job", body = JobStatus),
    ))]
pub(super) async fn status(State(service): State<Arc<Service>>, Extension(who): Caller, JobId(id): JobId) -> Response {
    answer(StatusCode::OK, blocking(&service, move |s| s.status(&who, &id)).await)
}

/// Cancel a queued or running job.
#[utoipa::path(delete, path = "/v1/jobs/{id}", tag = "jobs", params(("id" = String, Path, description = "The job's id")),
    responses(
        (status = 200, description = "The job, cancelled", body = JobStatus),
        (status = 409, description = "already_ended: the job has ended", body = ApiError),
    ))]
pub(super) async fn cancel(State(service): State<Arc<Service>>, Extension(who): Caller, JobId(id): JobId) -> Response {
    answer(StatusCode::OK, blocking(&service, move |s| s.cancel(&who, &id)).await)
}

/// A completed job's result: its spikes, voltage traces and counts.
///
/// JSON by default; `Accept: application/x-ndjson` gives the same result as newline-delimited
/// `StreamRecord`s (header, batches, voltage traces, summary), as `s2 run --format ndjson` writes.
#[utoipa::path(get, path = "/v1/jobs/{id}/result", tag = "jobs", params(("id" = String, Path, description = "The job's id")),
    responses(
        (status = 200, description = "The result", content(
            (RunResult = "application/json"),
            (StreamRecord = "application/x-ndjson"),
        )),
        (status = 409, description = "not_completed: the job has no result (yet)", body = ApiError),
    ))]
pub(super) async fn result(
    State(service): State<Arc<Service>>,
    Extension(who): Caller,
    JobId(id): JobId,
    headers: HeaderMap,
    on: On,
) -> Response {
    let ndjson = accepts(&headers, "application/x-ndjson");
    let (looked_up, reader) = (id.clone(), service.clone());
    let record_bytes = match blocking(&service, move |s| s.result_record_bytes(&who, &looked_up)).await {
        Ok(bytes) => bytes,
        Err(refusal) => return refusal,
    };
    // Its share of the memory of all answers under way, waited for (within the request's time).
    let Ok(permit) = results::ANSWERS.acquire_many(results::cost_kib(record_bytes)).await else {
        return error(ErrorCode::Internal, "the answers' budget closed", None);
    };
    let read = tokio::task::spawn_blocking(move || reader.store.result_record(&id).map(|r| (r, id))).await;
    let (record, id) = match read {
        Ok(Ok((Some(record), id))) => (record, id),
        Ok(Ok((None, id))) => return error(ErrorCode::NotFound, format!("job {id} has gone"), None),
        Ok(Err(e)) => return crate::error::ServiceError::from(e).into_response(),
        Err(e) => return internal(e),
    };
    let (tx, rx) = tokio::sync::mpsc::channel(results::BACKLOG);
    let connection = on.map(|on| on.0);
    let stall = connection.as_ref().map_or(HttpLimits::default().stream_stall, |c| c.admission().limits().stream_stall);
    tokio::task::spawn_blocking(move || {
        let _held = permit;
        let mut out = results::Chunks::new(tx, stall);
        let pages = |from| {
            service.store.batches_page(&id, from, results::PAGE.0, results::PAGE.1).map_err(std::io::Error::other)
        };
        let written = results::write(record, pages, ndjson, &mut out).and_then(|()| std::io::Write::flush(&mut out));
        if let Err(error) = written {
            tracing::info!(%id, %error, "a result's answer ended early");
            match error.kind() {
                std::io::ErrorKind::TimedOut => {
                    connection.inspect(|c| c.close());
                }
                std::io::ErrorKind::BrokenPipe => {}
                _ => out.fail(error),
            }
        }
    });
    let content_type = if ndjson { "application/x-ndjson" } else { "application/json" };
    ([(header::CONTENT_TYPE, content_type)], received(rx)).into_response()
}

/// A job's spec as it was submitted (validated): its network, stimulus and run settings.
#[utoipa::path(get, path = "/v1/jobs/{id}/spec", tag = "jobs", params(("id" = String, Path, description = "The job's id")),
    responses((status = 200, description = "The job", body = Job)))]
pub(super) async fn spec(State(service): State<Arc<Service>>, Extension(who): Caller, JobId(id): JobId) -> Response {
    answer(StatusCode::OK, blocking(&service, move |s| s.spec(&who, &id)).await)
}

/// Steer a live job.
///
/// A `LiveMessage` for a queued or running live job (kept for its start while it waits); it
/// also renews the job's lease.
#[utoipa::path(post, path = "/v1/jobs/{id}/input", tag = "jobs", params(("id" = String, Path, description = "The job's id")),
    request_body = LiveMessage,
    responses(
        (status = 202, description = "Accepted"),
        (status = 400, description = "bad_request: not a LiveMessage", body = ApiError),
        (status = 409, description = "not_live: not a queued or running live job", body = ApiError),
        (status = 413, description = "too_large: the body is over 1 MiB", body = ApiError),
    ))]
pub(super) async fn input(
    State(service): State<Arc<Service>>,
    Extension(who): Caller,
    JobId(id): JobId,
    body: Body,
) -> Response {
    let body = match read_body(body, MAX_INPUT_BODY).await {
        Ok(bytes) => bytes,
        Err(refusal) => return refusal,
    };
    let message = match codec::from_json::<LiveMessage>(&String::from_utf8_lossy(&body)) {
        Ok(message) => message,
        Err(e) => return undecodable(&e),
    };
    match blocking(&service, move |s| s.live_input(&who, &id, message)).await {
        Ok(()) => StatusCode::ACCEPTED.into_response(),
        Err(refusal) => refusal,
    }
}

/// Pin a job: it is kept past the service's retention (and its owner's store quota's
/// compaction) until unpinned.
#[utoipa::path(put, path = "/v1/jobs/{id}/pin", tag = "jobs", params(("id" = String, Path, description = "The job's id")),
    responses((status = 200, description = "The job, pinned", body = JobStatus)))]
pub(super) async fn pin(State(service): State<Arc<Service>>, Extension(who): Caller, JobId(id): JobId) -> Response {
    answer(StatusCode::OK, blocking(&service, move |s| s.pin(&who, &id, true)).await)
}

/// Unpin a job: the retention applies to it again.
#[utoipa::path(delete, path = "/v1/jobs/{id}/pin", tag = "jobs", params(("id" = String, Path, description = "The job's id")),
    responses((status = 200, description = "The job, unpinned", body = JobStatus)))]
pub(super) async fn unpin(State(service): State<Arc<Service>>, Extension(who): Caller, JobId(id): JobId) -> Response {
    answer(StatusCode::OK, blocking(&service, move |s| s.pin(&who, &id, false)).await)
}
