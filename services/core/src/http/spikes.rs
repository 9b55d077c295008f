//! Spike streams: a job's stored batches, then its live ones, over NDJSON or SSE.

use super::{accepts, bad_query, blocking, error, events, streamed, Caller, JobId, Lines, ServerSentEvent};
use crate::events::JobEvent;
use crate::service::Service;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Query, State};
use axum::http::HeaderMap;
use axum::response::Response;
use axum::Extension;
use s2_proto::service::{ApiError, ErrorCode};
use s2_proto::{codec, StreamRecord};
use serde::Deserialize;
use std::sync::Arc;

/// Where a stream starts.
#[derive(Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub(super) struct SpikesQuery {
    /// The first batch's sequence number (default 0: from the start); the store numbers batches
    /// within 63 bits.
    #[param(maximum = 9_223_372_036_854_775_807_u64)]
    from_seq: Option<u64>,
}

/// Batches a follower reads from the store at a time, at most, and the stored bytes after which
/// a page ends (a page always has one batch, however large).
const PAGE: (u32, u64) = (64, 256 << 10);

/// Lines waiting for a slow client (each a whole batch).
const BACKLOG: usize = 2;

/// How often a follower looks in the store for batches no event brought.
const STORE_POLL: std::time::Duration = std::time::Duration::from_secs(1);

/// How long a follower that missed a batch waits for the store to catch up before it looks
/// again (a live job's batches reach the store from a writer thread, just after they are sent).
const CATCH_UP: std::time::Duration = std::time::Duration::from_millis(10);

/// A job's spike batches, stored then live, until the job ends.
///
/// From `from_seq` on. NDJSON by default (one `StreamRecord` of type `batch` per line);
/// `Accept: text/event-stream` gives server-sent events (`event: batch`, the same JSON as data).
#[utoipa::path(get, path = "/v1/jobs/{id}/spikes", tag = "jobs",
    params(("id" = String, Path, description = "The job's id"), SpikesQuery),
    responses(
        (status = 200, description = "The stream", content(
            (StreamRecord = "application/x-ndjson"),
            (ServerSentEvent = "text/event-stream"),
        )),
        (status = 400, description = "bad_request: a query that is not `from_seq` as a whole number below 2^63", body = ApiError),
    ))]
pub(super) async fn spikes(
    State(service): State<Arc<Service>>,
    Extension(who): Caller,
    JobId(id): JobId,
    q: Result<Query<SpikesQuery>, QueryRejection>,
    headers: HeaderMap,
) -> Response {
    let Query(q) = match q {
        Ok(q) => q,
        Err(rejection) => return bad_query(rejection),
    };
    let from_seq = q.from_seq.unwrap_or(0);
    if from_seq > i64::MAX as u64 {
        return error(ErrorCode::BadRequest, format!("from_seq {from_seq} is above 2^63 - 1"), Some("from_seq".into()));
    }
    let (check_who, check_id) = (who.clone(), id.clone());
    if let Err(refusal) = blocking(&service, move |s| s.status(&check_who, &check_id)).await {
        return refusal;
    }
    let sse = accepts(&headers, "text/event-stream");
    let (lines, response) = if sse { events("batch", BACKLOG) } else { streamed("application/x-ndjson", BACKLOG) };
    tokio::spawn(follow(service, id, from_seq, sse, lines));
    response
}

/// Send job `id`'s batches from `next` to `lines` until the job ends or the client goes: those in
/// the store first, then each from the job's events — reading the store again for any it
/// missed (it came late, or fell behind).
async fn follow(service: Arc<Service>, id: String, mut next: u64, sse: bool, lines: Lines) {
    let send = |batch: &s2_proto::SpikeBatch| {
        let line = codec::to_json(&StreamRecord::Batch(batch.clone()));
        // An event's data is the line; NDJSON ends each line itself.
        if sse {
            line
        } else {
            line + "\n"
        }
    };
    // Subscribed before the first read of the store: no batch falls between the two.
    let mut subscription = service.events.subscribe(&id);
    loop {
        // Read the state first: batches stored before a terminal state are then all seen.
        let Some(state) = read(&service, &id, super::super::store::Store::state).await.flatten() else { return };
        // The store from `next` on, a page at a time: a follower holds a page, never the run.
        loop {
            let from = next;
            let page = read(&service, &id, move |store, id| store.batches_page(id, from, PAGE.0, PAGE.1));
            let Some(page) = page.await else { return };
            if page.is_empty() {
                break;
            }
            for batch in page {
                if batch.seq < next {
                    continue;
                }
                next = batch.seq + 1;
                if !lines.send(send(&batch)).await {
                    return;
                }
            }
        }
        if state.is_terminal() {
            return;
        }
        // New batches as they come; anything out of order sends the follower back to the store.
        loop {
            let event = tokio::select! {
                event = subscription.receiver.recv() => event,
                // A client that goes while the job waits or runs quietly frees its stream now.
                () = lines.closed() => return,
                // A job another service of the lab runs publishes nothing here: its batches
                // are in the store.
                () = tokio::time::sleep(STORE_POLL) => break,
            };
            match event {
                Ok(JobEvent::Batch(batch)) if batch.seq < next => {}
                Ok(JobEvent::Batch(batch)) if batch.seq == next => {
                    next += 1;
                    if !lines.send(send(&batch)).await {
                        return;
                    }
                }
                Ok(JobEvent::Batch(_)) => {
                    tokio::time::sleep(CATCH_UP).await;
                    break;
                }
                Ok(JobEvent::Status(status)) if status.state.is_terminal() => break,
                Ok(_) => {}
                // Lagged or closed: the store again, which has what was missed and says if the job ended.
                Err(_) => break,
            }
        }
    }
}

/// `query` of the store for job `id`, off the runtime's threads; `None` if the store failed.
async fn read<T: Send + 'static>(
    service: &Arc<Service>,
    id: &str,
    query: impl FnOnce(&crate::store::Store, &str) -> Result<T, crate::store::StoreError> + Send + 'static,
) -> Option<T> {
    let (service, id) = (service.clone(), id.to_string());
    match tokio::task::spawn_blocking(move || query(&service.store, &id)).await {
        Ok(Ok(value)) => Some(value),
        Ok(Err(error)) => {
            tracing::error!(%error, "reading batches for a stream");
            None
        }
        Err(_) => None,
    }
}
