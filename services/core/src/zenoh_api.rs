//! The zenoh API of a service, under a prefix such as `s2/gateway` (documented in
//! `services/core/ZENOH_API.md`; payloads are `s2_proto` types in postcard or JSON,
//! [`PayloadEncoding`]: a query is answered in its payload's encoding, a job publishes in its
//! submission's):
//!
//! | key | kind | payload |
//! |---|---|---|
//! | `PREFIX/submit` | queryable | `Submission` → `Answer::Job(JobStatus)` or `Answer::Error` |
//! | `PREFIX/jobs` | queryable | → `Answer::Jobs(Vec<JobStatus>)` |
//! | `PREFIX/jobs/ID/status` | queryable | → `Answer::Job` |
//! | `PREFIX/jobs/ID/cancel` | queryable | → `Answer::Job` |
//! | `PREFIX/jobs/ID/batches` | queryable | `u64` from_seq → one `SpikeBatch` reply per stored batch |
//! | `PREFIX/owners/OWNER/jobs/ID/events` | publication | `JobStatus` at every state change |
//! | `PREFIX/owners/OWNER/jobs/ID/spikes` | publication | `SpikeBatch`, sequence numbers from 0 |
//! | `PREFIX/owners/OWNER/jobs/ID/polar` | publication | `PolarState` of a live sequence generator, per batch |
//! | `PREFIX/jobs/ID/input` | subscription | `LiveMessage` to a live job (token attached); the owner's renew its lease |
//! | `PREFIX/sessions/open` | queryable | `SessionRequest` → `Answer::Session(SessionStatus)`; runs are `submit`s naming it |
//! | `PREFIX/sessions` | queryable | `bool` closed ones too (none: no) → `Answer::Sessions(Vec<SessionStatus>)` |
//! | `PREFIX/sessions/ID/status` | queryable | → `Answer::Session` |
//! | `PREFIX/sessions/ID/close` | queryable | → `Answer::Session` |
//! | `PREFIX/admin/ACTION` | queryable | → `Answer::Admin(AdminState)`; ACTION: state, pause, resume, drain, quarantine, release |
//! | `PREFIX/alive` | liveliness token | – |
//!
//! Every query carries the caller's bearer token as its attachment (UTF-8); without a known
//! token the answer is `Answer::Error` with code `unauthorized`. Tokens and payloads are bounded
//! ([`MAX_TOKEN`], the HTTP API's body limits), and checked — token first — before anything is
//! copied or decoded; zenoh itself drops any message over [`MAX_MESSAGE`] as it arrives.

use crate::auth::Identity;
use crate::error::ServiceError;
use crate::events::JobEvent;
use crate::http::{MAX_BODY, MAX_INPUT_BODY};
use crate::service::Service;
use s2_proto::codec::PayloadEncoding;
use s2_proto::live::LiveMessage;
use s2_proto::service::{AdminAction, ApiError, ErrorCode, SessionRequest, Submission};
use s2_proto::zenoh_api::{publication_key, Answer, Publication};
use std::sync::Arc;
use zenoh::bytes::Encoding;
use zenoh::Wait;

fn error(code: ErrorCode, message: impl Into<String>) -> Answer {
    Answer::Error(ApiError::new(code, message))
}

fn answer<T>(outcome: Result<T, ServiceError>, wrap: impl FnOnce(T) -> Answer) -> Answer {
    outcome.map_or_else(|e| Answer::Error(e.api()), wrap)
}

/// Longest bearer token taken from an attachment, in bytes (tokens are 32 hex digits).
pub const MAX_TOKEN: usize = 1024;

/// Largest zenoh message a service takes, in bytes: the largest body of its API and room for
/// the message's key and attachment. zenoh reassembles a fragmented message before anyone sees
/// it, so a bound on payloads alone would come after a huge one is in memory; past this one it
/// drops the message while it arrives.
pub const MAX_MESSAGE: usize = MAX_BODY + (1 << 20);

/// Keep `config`'s largest reassembled message at [`MAX_MESSAGE`], or below where it says less.
pub fn bound_messages(config: &mut zenoh::Config) -> anyhow::Result<()> {
    const KEY: &str = "transport/link/rx/max_message_size";
    let configured = config.get_json(KEY).ok().and_then(|json| json.parse::<usize>().ok()).unwrap_or(usize::MAX);
    config
        .insert_json5(KEY, &configured.min(MAX_MESSAGE).to_string())
        .map_err(|e| anyhow::anyhow!("zenoh configuration {KEY}: {e}"))
}

/// The encoding a payload's zenoh `Encoding` stands for (none: postcard).
fn payload_encoding(encoding: Option<&Encoding>) -> PayloadEncoding {
    encoding.map_or(PayloadEncoding::Postcard, |e| PayloadEncoding::from_mime(&e.to_string()))
}

/// The zenoh `Encoding` a payload in `encoding` travels with.
fn zenoh_encoding(encoding: PayloadEncoding) -> Encoding {
    encoding.mime().map_or(Encoding::ZENOH_BYTES, Encoding::from)
}

/// Whose `token` (an attachment) this is; nothing is copied from a token too long to be one.
fn identify(service: &Service, token: Option<&zenoh::bytes::ZBytes>) -> Result<Identity, ApiError> {
    let token = match token {
        None => return Err(ApiError::new(ErrorCode::Unauthorized, "missing token: attach it to the query")),
        Some(token) if token.len() > MAX_TOKEN => {
            return Err(ApiError::new(ErrorCode::Unauthorized, format!("the token is over {MAX_TOKEN} bytes")))
        }
        Some(token) => token.to_bytes(),
    };
    service
        .auth
        .identify(&String::from_utf8_lossy(&token))
        .ok_or_else(|| ApiError::new(ErrorCode::Unauthorized, "unknown token"))
}

/// Answer one query of `who` on `PREFIX/VERB` or `PREFIX/jobs/ID/VERB` through `reply`, its
/// payload and answers in `encoding`: most give one `Answer`; `batches` gives one `SpikeBatch`
/// per stored batch, or an error reply holding an `Answer::Error`.
fn handle(
    service: &Service,
    who: &Identity,
    path: &[&str],
    payload: &[u8],
    encoding: PayloadEncoding,
    reply: &mut dyn FnMut(Vec<u8>),
) -> Result<(), ApiError> {
    let mut one = |answer: Answer| {
        reply(encoding.encode(&answer));
        Ok(())
    };
    match path {
        ["submit"] => one(match encoding.decode::<Submission>(payload) {
            Err(e) => Answer::Error(ApiError::undecodable(&e)),
            Ok(mut submission) => {
                // A job submitted in JSON publishes in JSON unless it says otherwise.
                submission.publication_encoding.get_or_insert(encoding);
                answer(service.submit(who, &submission).map(Box::new), Answer::Job)
            }
        }),
        ["jobs"] => one(answer(service.list(who, None, None), Answer::Jobs)),
        ["jobs", id, "batches"] => {
            // No payload, or JSON's `null`: from the first batch.
            let from = match payload {
                [] | b"null" => 0,
                bytes => encoding.decode::<u64>(bytes).map_err(|e| ApiError {
                    field: Some("from_seq".into()),
                    ..ApiError::new(ErrorCode::BadRequest, format!("from_seq: {e}"))
                })?,
            };
            service.batches(who, id, from, |batch| reply(encoding.encode(batch))).map_err(|e| e.api())
        }
        ["jobs", id, "status"] => one(answer(service.status(who, id).map(Box::new), Answer::Job)),
        ["jobs", id, "cancel"] => one(answer(service.cancel(who, id).map(Box::new), Answer::Job)),
        ["sessions", "open"] => one(match encoding.decode::<SessionRequest>(payload) {
            Err(e) => Answer::Error(ApiError::undecodable(&e)),
            Ok(request) => answer(service.open_session(who, &request).map(Box::new), Answer::Session),
        }),
        ["sessions"] => {
            let closed = match payload {
                [] | b"null" => false,
                bytes => encoding.decode::<bool>(bytes).map_err(|e| ApiError {
                    field: Some("closed".into()),
                    ..ApiError::new(ErrorCode::BadRequest, format!("closed: {e}"))
                })?,
            };
            one(answer(service.list_sessions(who, closed), Answer::Sessions))
        }
        ["sessions", id, "status"] => one(answer(service.session_status(who, id).map(Box::new), Answer::Session)),
        ["sessions", id, "close"] => one(answer(service.close_session(who, id).map(Box::new), Answer::Session)),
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
    let (outbox, publications) = std::sync::mpsc::sync_channel::<(String, Vec<u8>, PayloadEncoding)>(1 << 16);
    let publisher_session = session.clone();
    std::thread::Builder::new().name("zenoh-publisher".into()).spawn(move || {
        for (key, bytes, encoding) in publications {
            // Express: send at once rather than wait to fill a batch; Block: never drop a spike batch.
            let put = publisher_session
                .put(key, bytes)
                .encoding(zenoh_encoding(encoding))
                .express(true)
                .congestion_control(zenoh::qos::CongestionControl::Block);
            if let Err(error) = put.wait() {
                tracing::warn!(%error, "zenoh publication");
            }
        }
    })?;
    let publish_prefix = prefix.clone();
    service.events.set_publisher(Box::new(move |job, event| {
        let encoding = job.encoding;
        let (what, bytes) = match event {
            JobEvent::Batch(batch) => (Publication::Spikes, encoding.encode(&**batch)),
            JobEvent::Status(status) => (Publication::Events, encoding.encode(&**status)),
            JobEvent::Polar(state) => (Publication::Polar, encoding.encode(state)),
        };
        outbox.send((publication_key(&publish_prefix, job.owner, job.id, what), bytes, encoding)).is_ok()
    }));
    // Live inputs: `LiveMessage`s (postcard or JSON, by their encoding) with the owner's token attached.
    let input_service = service.clone();
    let input_prefix = prefix.clone();
    let _inputs = session
        .declare_subscriber(s2_proto::zenoh_api::input_key(&prefix, "*"))
        .callback(move |sample| {
            let key = sample.key_expr().as_str();
            let id = key.strip_prefix(&input_prefix).unwrap_or(key).split('/').nth(2).unwrap_or("").to_string();
            let who = match identify(&input_service, sample.attachment()) {
                Ok(who) => who,
                Err(refusal) => {
                    tracing::warn!(job = %id, message = refusal.message, "live input ignored");
                    return;
                }
            };
            if sample.payload().len() > MAX_INPUT_BODY {
                tracing::warn!(job = %id, bytes = sample.payload().len(), "live input over the size limit: ignored");
                return;
            }
            let encoding = payload_encoding(Some(sample.encoding()));
            match encoding.decode::<LiveMessage>(&sample.payload().to_bytes()) {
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
    let requests = session.declare_queryable(format!("{prefix}/**")).await.map_err(zerr)?;
    let _alive = session.liveliness().declare_token(format!("{prefix}/alive")).await.map_err(zerr)?;
    tracing::info!(%prefix, "zenoh API ready");
    while let Ok(query) = requests.recv_async().await {
        let service = service.clone();
        let key = query.key_expr().as_str().to_string();
        let path: Vec<String> =
            key.strip_prefix(&prefix).unwrap_or(&key).trim_start_matches('/').split('/').map(String::from).collect();
        // The token first, then the payload's size: nothing is copied for a stranger or a flood.
        let size = query.payload().map_or(0, zenoh::bytes::ZBytes::len);
        let who = identify(&service, query.attachment()).and_then(|who| match size {
            size if size > MAX_BODY => {
                Err(ApiError::new(ErrorCode::TooLarge, format!("the payload is over {MAX_BODY} bytes")))
            }
            _ => Ok(who),
        });
        let payload = match &who {
            Ok(_) => query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default(),
            Err(_) => Vec::new(),
        };
        let encoding = payload_encoding(query.encoding());
        // Store work blocks: off the runtime's threads, one task per query; replies leave as
        // they are made (a stream of batches is never held whole).
        tokio::task::spawn_blocking(move || {
            let mut reply = |bytes: Vec<u8>| {
                let _ = query
                    .reply(query.key_expr().clone(), bytes)
                    .encoding(zenoh_encoding(encoding))
                    .express(true)
                    .wait();
            };
            let path: Vec<&str> = path.iter().map(String::as_str).collect();
            let outcome = match who {
                Ok(who) => handle(&service, &who, &path, &payload, encoding, &mut reply),
                Err(refusal) => {
                    reply(encoding.encode(&Answer::Error(refusal)));
                    Ok(())
                }
            };
            if let Err(refusal) = outcome {
                let _ =
                    query.reply_err(encoding.encode(&Answer::Error(refusal))).encoding(zenoh_encoding(encoding)).wait();
            }
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_services_zenoh_messages_are_bounded_by_its_largest_body_or_less_where_configured() {
        let size = |config: &zenoh::Config| config.get_json("transport/link/rx/max_message_size").unwrap();
        let mut config = zenoh::Config::default();
        bound_messages(&mut config).unwrap();
        assert_eq!(size(&config), MAX_MESSAGE.to_string());
        config.insert_json5("transport/link/rx/max_message_size", "65536").unwrap();
        bound_messages(&mut config).unwrap();
        assert_eq!(size(&config), "65536");
    }
}
