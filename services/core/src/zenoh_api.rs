//! The zenoh API of a service, under a prefix such as `s2/gateway` (documented in
//! `services/core/ZENOH_API.md`; payloads are postcard-encoded `s2_proto` types):
//!
//! | key | kind | payload |
//! |---|---|---|
//! | `PREFIX/submit` | queryable | `Submission` → `Answer::Job(JobStatus)` or `Answer::Error` |
//! | `PREFIX/jobs` | queryable | → `Answer::Jobs(Vec<JobStatus>)` |
//! | `PREFIX/jobs/ID/status` | queryable | → `Answer::Job` |
//! | `PREFIX/jobs/ID/cancel` | queryable | → `Answer::Job` |
//! | `PREFIX/jobs/ID/batches` | queryable | `u64` from_seq → one `SpikeBatch` reply per stored batch |
//! | `PREFIX/jobs/ID/events` | publication | `JobStatus` at every state change |
//! | `PREFIX/jobs/ID/spikes` | publication | `SpikeBatch`, sequence numbers from 0 |
//! | `PREFIX/jobs/ID/polar` | publication | `PolarState` of a live sequence generator, per batch |
//! | `PREFIX/jobs/ID/input` | subscription | `LiveMessage` to a live job (token attached) |
//! | `PREFIX/jobs/ID/lease` | liveliness (owner's) | holds a live job's lease while present |
//! | `PREFIX/admin/ACTION` | queryable | → `Answer::Admin(AdminState)`; ACTION: state, pause, resume, drain, quarantine, release |
//! | `PREFIX/alive` | liveliness token | – |
//!
//! Every query carries the caller's bearer token as its attachment (UTF-8); without a known
//! token the answer is `Answer::Error` with code `unauthorized`.

use crate::auth::Identity;
use crate::error::ServiceError;
use crate::events::JobEvent;
use crate::service::Service;
use s2_proto::codec;
use s2_proto::live::LiveMessage;
use s2_proto::service::{AdminAction, ApiError, ErrorCode, Submission};
use s2_proto::zenoh_api::Answer;
use std::sync::Arc;
use zenoh::Wait;

fn error(code: ErrorCode, message: impl Into<String>) -> Answer {
    Answer::Error(ApiError::new(code, message))
}

fn answer<T>(outcome: Result<T, ServiceError>, wrap: impl FnOnce(T) -> Answer) -> Answer {
    outcome.map(wrap).unwrap_or_else(|e| Answer::Error(e.api()))
}

/// The caller of a query: the bearer token is the query's attachment.
fn caller(service: &Service, query: &zenoh::query::Query) -> Result<Identity, ApiError> {
    let token = query.attachment().map(|a| a.to_bytes().into_owned()).unwrap_or_default();
    if token.is_empty() {
        return Err(ApiError::new(ErrorCode::Unauthorized, "missing token: attach it to the query"));
    }
    service
        .auth
        .identify(&String::from_utf8_lossy(&token))
        .ok_or_else(|| ApiError::new(ErrorCode::Unauthorized, "unknown token"))
}

/// Answer one query of `who` on `PREFIX/VERB` or `PREFIX/jobs/ID/VERB`: most give one
/// `Answer`; `batches` gives one `SpikeBatch` per stored batch, or an error reply holding an
/// `Answer::Error`.
fn handle(service: &Service, who: &Identity, path: &[&str], payload: &[u8]) -> Result<Vec<Vec<u8>>, ApiError> {
    let one = |answer: Answer| Ok(vec![codec::to_postcard(&answer)]);
    match path {
        ["submit"] => one(match codec::from_postcard::<Submission>(payload) {
            Err(e) => error(ErrorCode::BadRequest, e.to_string()),
            Ok(submission) => answer(service.submit(who, &submission), Answer::Job),
        }),
        ["jobs"] => one(answer(service.list(who, None, None), Answer::Jobs)),
        ["jobs", id, "batches"] => {
            let from = codec::from_postcard::<u64>(payload).unwrap_or(0);
            match service.batches(who, id, from) {
                Ok(batches) => Ok(batches.iter().map(codec::to_postcard).collect()),
                Err(e) => Err(e.api()),
            }
        }
        ["jobs", id, "status"] => one(answer(service.status(who, id), Answer::Job)),
        ["jobs", id, "cancel"] => one(answer(service.cancel(who, id), Answer::Job)),
        ["admin", action] => one(match AdminAction::parse(action) {
            Some(action) => answer(service.admin(who, action), Answer::Admin),
            None => Answer::Error(ServiceError::NoSuchAction(action.to_string()).api()),
        }),
        other => one(error(ErrorCode::BadRequest, format!("unknown request {}", other.join("/")))),
    }
}

/// Serve `service` on `session` under `prefix` until the session closes.
pub async fn serve(service: Arc<Service>, session: zenoh::Session, prefix: String) -> anyhow::Result<()> {
    let zerr = |e: zenoh::Error| anyhow::anyhow!("zenoh: {e}");
    // Publications leave from a thread of their own, so that a slow network or subscriber never
    // holds up a worker (a live job's ticks); the queue between is deep and blocks only when full.
    let (outbox, publications) = std::sync::mpsc::sync_channel::<(String, Vec<u8>)>(1 << 16);
    let publisher_session = session.clone();
    std::thread::Builder::new().name("zenoh-publisher".into()).spawn(move || {
        for (key, bytes) in publications {
            // Express: send at once rather than wait to fill a batch; Block: never drop a spike batch.
            let put = publisher_session
                .put(key, bytes)
                .express(true)
                .congestion_control(zenoh::qos::CongestionControl::Block);
            if let Err(error) = put.wait() {
                tracing::warn!(%error, "zenoh publication");
            }
        }
    })?;
    let publish_prefix = prefix.clone();
    service.events.set_publisher(Box::new(move |id, event| {
        let (key, bytes) = match event {
            JobEvent::Batch(batch) => (format!("{publish_prefix}/jobs/{id}/spikes"), codec::to_postcard(&**batch)),
            JobEvent::Status(status) => (format!("{publish_prefix}/jobs/{id}/events"), codec::to_postcard(&**status)),
            JobEvent::Polar(state) => (format!("{publish_prefix}/jobs/{id}/polar"), codec::to_postcard(state)),
        };
        outbox.send((key, bytes)).is_ok()
    }));
    // Live inputs: postcard `LiveMessage`s with the owner's token attached.
    let input_service = service.clone();
    let input_prefix = prefix.clone();
    let _inputs = session
        .declare_subscriber(format!("{prefix}/jobs/*/input"))
        .callback(move |sample| {
            let key = sample.key_expr().as_str();
            let id = key.strip_prefix(&input_prefix).unwrap_or(key).split('/').nth(2).unwrap_or("").to_string();
            let token = sample.attachment().map(|a| a.to_bytes().into_owned()).unwrap_or_default();
            let Some(who) = input_service.auth.identify(&String::from_utf8_lossy(&token)) else {
                tracing::warn!(job = %id, "live input without a known token: ignored");
                return;
            };
            match codec::from_postcard::<LiveMessage>(&sample.payload().to_bytes()) {
                Ok(message) => {
                    if let Err(error) = input_service.live_input(&who, &id, message) {
                        tracing::warn!(job = %id, %error, "live input refused");
                    }
                }
                Err(error) => tracing::warn!(job = %id, %error, "undecodable live input"),
            }
        })
        .await
        .map_err(zerr)?;
    // Leases: the owner's liveliness token `PREFIX/jobs/ID/lease`.
    let lease_service = service.clone();
    let lease_prefix = prefix.clone();
    let _leases = session
        .liveliness()
        .declare_subscriber(format!("{prefix}/jobs/*/lease"))
        .history(true)
        .callback(move |sample| {
            let key = sample.key_expr().as_str();
            let id = key.strip_prefix(&lease_prefix).unwrap_or(key).split('/').nth(2).unwrap_or("");
            lease_service.lease_token(id, sample.kind() == zenoh::sample::SampleKind::Put);
        })
        .await
        .map_err(zerr)?;
    let requests = session.declare_queryable(format!("{prefix}/**")).await.map_err(zerr)?;
    let _alive = session.liveliness().declare_token(format!("{prefix}/alive")).await.map_err(zerr)?;
    tracing::info!(%prefix, "zenoh API ready");
    while let Ok(query) = requests.recv_async().await {
        let service = service.clone();
        let key = query.key_expr().as_str().to_string();
        let path: Vec<String> =
            key.strip_prefix(&prefix).unwrap_or(&key).trim_start_matches('/').split('/').map(String::from).collect();
        let payload = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
        let who = caller(&service, &query);
        // Store work blocks: off the runtime's threads, one task per query.
        tokio::spawn(async move {
            let replies = tokio::task::spawn_blocking(move || match who {
                Ok(who) => handle(&service, &who, &path.iter().map(String::as_str).collect::<Vec<_>>(), &payload),
                Err(refusal) => Ok(vec![codec::to_postcard(&Answer::Error(refusal))]),
            })
            .await
            .unwrap_or_else(|e| Err(ApiError::new(ErrorCode::Internal, e.to_string())));
            match replies {
                Ok(replies) => {
                    for reply in replies {
                        let _ = query.reply(query.key_expr().clone(), reply).express(true).await;
                    }
                }
                Err(refusal) => {
                    let _ = query.reply_err(codec::to_postcard(&Answer::Error(refusal))).await;
                }
            }
        });
    }
    Ok(())
}
