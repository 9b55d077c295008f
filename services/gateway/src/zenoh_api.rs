//! The zenoh API of a service, under a prefix such as `s2/gateway` (documented in
//! `services/gateway/ZENOH_API.md`; payloads are postcard-encoded `s2_proto` types):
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
//! | `PREFIX/alive` | liveliness token | – |

use crate::service::{CancelError, Event, Service, SubmitError};
use s2_proto::codec;
use s2_proto::service::{ApiError, Submission};
use s2_proto::zenoh_api::Answer;
use std::sync::Arc;
use zenoh::Wait;

/// A zenoh session that stays on loopback: peer mode, multicast scouting off, listening and
/// connecting only where told.
pub fn config(listen: &[String], connect: &[String]) -> anyhow::Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let list = |endpoints: &[String]| serde_json::to_string(endpoints).expect("strings serialise");
    c.insert_json5("mode", r#""peer""#).map_err(|e| anyhow::anyhow!("zenoh config: {e}"))?;
    c.insert_json5("scouting/multicast/enabled", "false").map_err(|e| anyhow::anyhow!("zenoh config: {e}"))?;
    c.insert_json5("listen/endpoints", &list(listen)).map_err(|e| anyhow::anyhow!("zenoh listen: {e}"))?;
    c.insert_json5("connect/endpoints", &list(connect)).map_err(|e| anyhow::anyhow!("zenoh connect: {e}"))?;
    Ok(c)
}

fn error(code: &str, message: impl Into<String>, field: Option<String>) -> Answer {
    Answer::Error(ApiError { code: code.into(), message: message.into(), field })
}

/// Serve `service` on `session` under `prefix` until the session closes.
pub async fn serve(service: Arc<Service>, session: zenoh::Session, prefix: String) -> anyhow::Result<()> {
    let zerr = |e: zenoh::Error| anyhow::anyhow!("zenoh: {e}");
    // Publications come from worker threads: the blocking `wait()` API suits them.
    let publisher_session = session.clone();
    let publish_prefix = prefix.clone();
    service.set_tap(Box::new(move |event| {
        let (key, bytes) = match event {
            Event::Batch(id, batch) => (format!("{publish_prefix}/jobs/{id}/spikes"), codec::to_postcard(batch)),
            Event::State(status) => (format!("{publish_prefix}/jobs/{}/events", status.id), codec::to_postcard(status)),
        };
        // Express: send at once rather than wait to fill a batch; Block: never drop a spike batch.
        let put =
            publisher_session.put(key, bytes).express(true).congestion_control(zenoh::qos::CongestionControl::Block);
        if let Err(error) = put.wait() {
            tracing::warn!(%error, "zenoh publication");
        }
    }));
    let submit = session.declare_queryable(format!("{prefix}/submit")).await.map_err(zerr)?;
    let jobs = session.declare_queryable(format!("{prefix}/jobs")).await.map_err(zerr)?;
    let per_job = session.declare_queryable(format!("{prefix}/jobs/*/*")).await.map_err(zerr)?;
    let _alive = session.liveliness().declare_token(format!("{prefix}/alive")).await.map_err(zerr)?;
    tracing::info!(%prefix, "zenoh API ready");
    loop {
        tokio::select! {
            query = submit.recv_async() => {
                let Ok(query) = query else { break };
                let service = service.clone();
                let payload = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
                let answer = tokio::task::spawn_blocking(move || match codec::from_postcard::<Submission>(&payload) {
                    Err(e) => error("bad_request", e.to_string(), None),
                    Ok(s) => match service.submit(&s.owner, s.target, s.priority, &s.job) {
                        Ok(id) => match service.status(&id) {
                            Ok(Some(status)) => Answer::Job(status),
                            Ok(None) => error("not_found", format!("no job {id}"), None),
                            Err(e) => error("internal", e.to_string(), None),
                        },
                        Err(SubmitError::Invalid(errors)) => {
                            error("invalid_job", errors.to_string(), errors.0.first().map(|e| format!("job.{}", e.path)))
                        }
                        Err(SubmitError::Quota { quota, message }) => {
                            error("quota_exceeded", message, Some(quota.into()))
                        }
                        Err(SubmitError::WrongTarget(t)) => {
                            error("wrong_target", format!("this service does not run {t} jobs"), Some("target".into()))
                        }
                        Err(e) => error("internal", e.to_string(), None),
                    },
                })
                .await
                .unwrap_or_else(|e| error("internal", e.to_string(), None));
                let _ = query.reply(query.key_expr().clone(), codec::to_postcard(&answer)).await;
            }
            query = jobs.recv_async() => {
                let Ok(query) = query else { break };
                let answer = match service.list(None, None) {
                    Ok(list) => Answer::Jobs(list),
                    Err(e) => error("internal", e.to_string(), None),
                };
                let _ = query.reply(query.key_expr().clone(), codec::to_postcard(&answer)).await;
            }
            query = per_job.recv_async() => {
                let Ok(query) = query else { break };
                let key = query.key_expr().as_str().to_string();
                let mut parts = key.rsplit('/');
                let (verb, id) = (parts.next().unwrap_or(""), parts.next().unwrap_or("").to_string());
                if verb == "batches" {
                    let from = query
                        .payload()
                        .and_then(|p| codec::from_postcard::<u64>(&p.to_bytes()).ok())
                        .unwrap_or(0);
                    if let Ok(batches) = service.store.batches_from(&id, from) {
                        for batch in batches {
                            let reply = query.reply(query.key_expr().clone(), codec::to_postcard(&batch)).express(true);
                            let _ = reply.await;
                        }
                    }
                    continue;
                }
                let answer = match verb {
                    "status" => match service.status(&id) {
                        Ok(Some(status)) => Answer::Job(status),
                        Ok(None) => error("not_found", format!("no job {id}"), None),
                        Err(e) => error("internal", e.to_string(), None),
                    },
                    "cancel" => match service.cancel(&id) {
                        Ok(status) => Answer::Job(status),
                        Err(CancelError::NotFound(_)) => error("not_found", format!("no job {id}"), None),
                        Err(e @ CancelError::Ended { .. }) => error("already_ended", e.to_string(), None),
                        Err(e) => error("internal", e.to_string(), None),
                    },
                    other => error("bad_request", format!("unknown request {other:?}"), None),
                };
                let _ = query.reply(query.key_expr().clone(), codec::to_postcard(&answer)).await;
            }
        }
    }
    Ok(())
}
