//! The lab at a glance: the service, its board's last hour, the queue and recent faults, once
//! or as server-sent events while it changes.

use super::{answer, blocking, events, Caller, ServerSentEvent};
use crate::service::Service;
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::Response;
use axum::Extension;
use s2_proto::service::LabView;
use std::sync::Arc;
use std::time::Duration;

/// How often a follower's view is taken again; it is sent only when it changed.
const REFRESH: Duration = Duration::from_secs(1);

/// The lab as the caller may see it: the service and its board, the board's utilisation by the
/// minute over the last hour, each runner's first queued jobs with their places and ETAs
/// (another user's job is only a place), and the board's recent faults.
#[utoipa::path(get, path = "/v1/lab", tag = "service",
    responses((status = 200, description = "The lab", body = LabView)))]
pub(super) async fn lab(State(service): State<Arc<Service>>, Extension(who): Caller) -> Response {
    answer(StatusCode::OK, blocking(&service, move |s| s.lab(&who).map_err(Into::into)).await)
}

/// The lab, followed: server-sent events `event: lab` whose data is a `LabView`, the first at
/// once, then each time the view changes (looked at every second), until the client goes.
#[utoipa::path(get, path = "/v1/lab/events", tag = "service",
    responses((status = 200, description = "Server-sent events, `event: lab`", body = ServerSentEvent, content_type = "text/event-stream")))]
pub(super) async fn lab_events(State(service): State<Arc<Service>>, Extension(who): Caller) -> Response {
    let (lines, response) = events("lab", 1);
    tokio::spawn(async move {
        let mut sent: Option<LabView> = None;
        loop {
            let who = who.clone();
            let Ok(view) = blocking(&service, move |s| s.lab(&who).map_err(Into::into)).await else { return };
            // The view's own time changes every second: compare without it.
            let unchanged = sent.as_ref().is_some_and(|last| *last == LabView { at_ms: last.at_ms, ..view.clone() });
            if !unchanged {
                if !lines.send(s2_proto::codec::to_json(&view)).await {
                    return;
                }
                sent = Some(view);
            }
            tokio::select! {
                () = tokio::time::sleep(REFRESH) => {}
                () = lines.closed() => return,
            }
        }
    });
    response
}
