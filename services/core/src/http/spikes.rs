//! Spike streams: a job's stored batches, then its live ones, over NDJSON or SSE.

use super::{blocking, internal, Caller};
use crate::events::JobEvent;
use crate::service::Service;
use axum::body::Body;
use axum::extract::{Path, Query, State};
use axum::http::{header, HeaderMap};
use axum::response::Response;
use axum::Extension;
use s2_proto::{codec, StreamRecord};
use serde::Deserialize;
use std::sync::Arc;

/// Where a stream starts.
#[derive(Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub(super) struct SpikesQuery {
    /// The first batch's sequence number (default 0: from the start).
    from_seq: Option<u64>,
}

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
            (String = "text/event-stream"),
        )),
    ))]
pub(super) async fn spikes(
    State(service): State<Arc<Service>>,
    Extension(who): Caller,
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
