//! Sessions: opening, listing, status and closing. A session's runs are jobs submitted with its
//! id (`POST /v1/jobs` with `session`).

use super::{answer, bad_query, blocking, Caller, JobId};
use crate::service::Service;
use axum::body::Body;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use axum::http::{HeaderMap, StatusCode};
use axum::response::Response;
use axum::Extension;
use s2_proto::service::{ApiError, SessionRequest, SessionStatus};
use serde::Deserialize;
use std::sync::Arc;

/// Ask for a session: a runner held for a while, whose runs start at once.
///
/// A `SessionRequest` as JSON (or postcard with `Content-Type: application/x-postcard`). The
/// session waits in the queue with the jobs (`queued`) until its runner is free, then holds it
/// (`open`) until its owner closes it, its time limit or its idle timeout. Runs are jobs
/// submitted with its id in `session`; they may be sent while it is queued. Its whole held time
/// counts as board time.
#[utoipa::path(post, path = "/v1/sessions", tag = "sessions",
    request_body(content(
        (SessionRequest = "application/json"),
        (SessionRequest = "application/x-postcard"),
    )),
    responses(
        (status = 201, description = "The session, queued", body = SessionStatus),
        (status = 400, description = "bad_request (`field`: limit_ms or idle_ms beyond what the service allows) or wrong_target", body = ApiError),
        (status = 403, description = "forbidden: a priority beyond what users may give (`field`: priority)", body = ApiError),
        (status = 413, description = "too_large: the body is over 16 MiB", body = ApiError),
        (status = 429, description = "quota_exceeded: `max_sessions_per_user` sessions queued or open, or `board_seconds_per_day` used", body = ApiError),
        (status = 503, description = "draining: the service takes no new work", body = ApiError),
    ))]
pub(super) async fn open(
    State(service): State<Arc<Service>>,
    Extension(who): Caller,
    headers: HeaderMap,
    body: Body,
) -> Response {
    let request: SessionRequest = match super::jobs::decoded(&headers, body).await {
        Ok(request) => request,
        Err(refusal) => return refusal,
    };
    answer(StatusCode::CREATED, blocking(&service, move |s| s.open_session(&who, &request)).await)
}

/// What a listing of sessions asks for.
#[derive(Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub(super) struct SessionQuery {
    /// Closed sessions too (default: only those queued or open).
    #[serde(default)]
    closed: bool,
}

/// The caller's sessions (an admin's: everyone's), newest first, at most 200.
#[utoipa::path(get, path = "/v1/sessions", tag = "sessions", params(SessionQuery),
    responses(
        (status = 200, description = "The sessions", body = Vec<SessionStatus>),
        (status = 400, description = "bad_request: the query does not decode", body = ApiError),
    ))]
pub(super) async fn list(
    State(service): State<Arc<Service>>,
    Extension(who): Caller,
    query: Result<Query<SessionQuery>, QueryRejection>,
) -> Response {
    let Query(query) = match query {
        Ok(query) => query,
        Err(rejection) => return bad_query(rejection),
    };
    answer(StatusCode::OK, blocking(&service, move |s| s.list_sessions(&who, query.closed)).await)
}

/// A session: its state, time held, runs.
#[utoipa::path(get, path = "/v1/sessions/{id}", tag = "sessions", params(("id" = String, Path, description = "The session's id")),
    responses(
        (status = 200, description = "The session", body = SessionStatus),
    ))]
pub(super) async fn status(State(service): State<Arc<Service>>, Extension(who): Caller, JobId(id): JobId) -> Response {
    answer(StatusCode::OK, blocking(&service, move |s| s.session_status(&who, &id)).await)
}

/// Close a session (its owner), or end it (an admin). A queued one closes at once, an open one
/// when the run under way has ended; its runs not yet started are cancelled.
#[utoipa::path(delete, path = "/v1/sessions/{id}", tag = "sessions", params(("id" = String, Path, description = "The session's id")),
    responses(
        (status = 200, description = "The session, closed or closing", body = SessionStatus),
    ))]
pub(super) async fn close(State(service): State<Arc<Service>>, Extension(who): Caller, JobId(id): JobId) -> Response {
    answer(StatusCode::OK, blocking(&service, move |s| s.close_session(&who, &id)).await)
}
