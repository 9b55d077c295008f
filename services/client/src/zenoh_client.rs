//! The zenoh API client (key expressions in `services/core/ZENOH_API.md`).

use crate::{ClientError, JobService};
use s2_proto::live::{LiveInput, LiveMessage, PolarState};
use s2_proto::service::{AdminState, JobStatus, SessionRequest, SessionStatus, Submission};
use s2_proto::zenoh_api::{publication_key, Answer, Publication};
use s2_proto::{codec, SpikeBatch};
use std::sync::Arc;
use std::time::{Duration, Instant};
use zenoh::Wait;

/// A client of one service's zenoh API, e.g. prefix `s2/gateway`.
pub struct ZenohClient {
    session: zenoh::Session,
    prefix: String,
    token: Vec<u8>,
    /// How long a query waits for its answers, and `connect` for the service (10 s by default).
    pub timeout: Duration,
}

/// The job an answer holds.
fn job_of(answer: Answer) -> Result<JobStatus, ClientError> {
    match answer {
        Answer::Job(status) => Ok(*status),
        other => Err(ClientError::Decode(format!("expected a job, got {other:?}"))),
    }
}

fn session_of(answer: Answer) -> Result<SessionStatus, ClientError> {
    match answer {
        Answer::Session(status) => Ok(*status),
        other => Err(ClientError::Decode(format!("expected a session, got {other:?}"))),
    }
}

/// Tries of a reading query that nobody answered ([`ZenohClient`]'s `read`).
const READ_TRIES: u32 = 3;

fn transport(e: impl std::fmt::Display) -> ClientError {
    ClientError::Transport(without_source_locations(&e.to_string()))
}

/// `message` without the ` at FILE.rs:LINE.` that zenoh's errors add to each cause: the places
/// in zenoh's own sources tell a user nothing.
fn without_source_locations(message: &str) -> String {
    let is_location = |token: &str| {
        token.trim_end_matches('.').rsplit_once(':').is_some_and(|(file, line)| {
            file.ends_with(".rs") && !line.is_empty() && line.bytes().all(|b| b.is_ascii_digit())
        })
    };
    let (mut plain, mut rest) = (String::new(), message);
    while let Some(at) = rest.find(" at ") {
        let tail = &rest[at + 4..];
        let end = tail.find(char::is_whitespace).unwrap_or(tail.len());
        if is_location(&tail[..end]) {
            plain.push_str(&rest[..at]);
        } else {
            plain.push_str(&rest[..at + 4 + end]);
        }
        rest = &tail[end..];
    }
    plain.push_str(rest);
    plain
}

/// A zenoh session configuration that stays where it is told: multicast scouting off, listening
/// on `listen` and connecting to `connect` only. A session that listens is a peer; one that only
/// connects (to a service, or the lab's router) is a client — peers route only to peers they
/// reach directly, so two peers that do not listen would never find each other through a router.
/// The services open theirs with it too.
///
/// With `file` (a zenoh json5 configuration: TLS and mTLS certificates, access control, …) the
/// session starts from it; the endpoints given here, if any, replace the file's, and multicast
/// scouting stays off whatever the file says.
pub fn session_config(
    file: Option<&std::path::Path>,
    listen: &[String],
    connect: &[String],
) -> Result<zenoh::Config, ClientError> {
    let mut c = match file {
        Some(path) => zenoh::Config::from_file(path)
            .map_err(|e| ClientError::Transport(format!("zenoh configuration {}: {e}", path.display())))?,
        None => zenoh::Config::default(),
    };
    if file.is_some() && listen.is_empty() && connect.is_empty() {
        c.insert_json5("scouting/multicast/enabled", "false").map_err(transport)?;
        return Ok(c);
    }
    let list = |endpoints: &[String]| serde_json::to_string(endpoints).expect("strings serialise");
    let mode = if listen.is_empty() && !connect.is_empty() { r#""client""# } else { r#""peer""# };
    c.insert_json5("mode", mode).map_err(transport)?;
    c.insert_json5("scouting/multicast/enabled", "false").map_err(transport)?;
    c.insert_json5("listen/endpoints", &list(listen)).map_err(transport)?;
    c.insert_json5("connect/endpoints", &list(connect)).map_err(transport)?;
    Ok(c)
}

impl ZenohClient {
    /// Open a client session that connects to `endpoints` only — the service itself or the
    /// lab's router; multicast scouting off — and wait until the service's liveliness token is
    /// visible. `token` goes with every query.
    pub fn connect(endpoints: &[String], prefix: &str, token: &str) -> Result<ZenohClient, ClientError> {
        ZenohClient::connect_with(None, endpoints, prefix, token)
    }

    /// The client's zenoh session (a bridge declares its own entities in it beside the API's).
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// [`ZenohClient::connect`] with a zenoh configuration `file` (for TLS, see
    /// [`session_config`]).
    pub fn connect_with(
        file: Option<&std::path::Path>,
        endpoints: &[String],
        prefix: &str,
        token: &str,
    ) -> Result<ZenohClient, ClientError> {
        let session = zenoh::open(session_config(file, &[], endpoints)?).wait().map_err(transport)?;
        let client = ZenohClient {
            session,
            prefix: prefix.trim_end_matches('/').to_string(),
            token: token.trim().as_bytes().to_vec(),
            timeout: Duration::from_secs(10),
        };
        let deadline = Instant::now() + client.timeout;
        loop {
            let replies =
                client.session.liveliness().get(format!("{}/alive", client.prefix)).wait().map_err(transport)?;
            if replies.recv().is_ok() {
                return Ok(client);
            }
            if Instant::now() > deadline {
                return Err(ClientError::Transport(format!(
                    "no service alive at {}/alive via {endpoints:?}",
                    client.prefix
                )));
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn ask(&self, key: String, payload: Vec<u8>) -> Result<Vec<Vec<u8>>, ClientError> {
        let replies = self
            .session
            .get(key)
            .payload(payload)
            .attachment(self.token.clone())
            .consolidation(zenoh::query::ConsolidationMode::None)
            .timeout(self.timeout)
            .wait()
            .map_err(transport)?;
        let mut out = Vec::new();
        while let Ok(reply) = replies.recv() {
            match reply.result() {
                Ok(sample) => out.push(sample.payload().to_bytes().into_owned()),
                Err(e) => {
                    let bytes = e.payload().to_bytes();
                    return Err(match codec::from_postcard::<Answer>(&bytes) {
                        Ok(Answer::Error(api)) => ClientError::Api(api),
                        _ => ClientError::Transport(String::from_utf8_lossy(&bytes).into_owned()),
                    });
                }
            }
        }
        Ok(out)
    }

    fn answer(&self, key: String, payload: Vec<u8>) -> Result<Answer, ClientError> {
        let replies = self.ask(key.clone(), payload)?;
        let first = replies.first().ok_or(ClientError::NoAnswer { key })?;
        match codec::from_postcard::<Answer>(first).map_err(|e| ClientError::Decode(e.to_string()))? {
            Answer::Error(e) => Err(ClientError::Api(e)),
            other => Ok(other),
        }
    }

    /// [`ZenohClient::answer`] for a query that only reads (a status, the job list), asked
    /// again — up to three times, 50 ms apart — when nobody answered at all: declarations reach
    /// a router asynchronously, so the service's queryable can be out of reach for a moment.
    /// Submissions and cancellations are never repeated.
    fn read(&self, key: String) -> Result<Answer, ClientError> {
        for _ in 1..READ_TRIES {
            match self.answer(key.clone(), Vec::new()) {
                Err(ClientError::NoAnswer { .. }) => std::thread::sleep(Duration::from_millis(50)),
                other => return other,
            }
        }
        self.answer(key, Vec::new())
    }

    fn job(&self, key: String, payload: Vec<u8>) -> Result<JobStatus, ClientError> {
        job_of(self.answer(key, payload)?)
    }

    /// Ask for a session (`PREFIX/sessions/open`); its runs are submissions naming it.
    pub fn open_session(&self, request: &SessionRequest) -> Result<SessionStatus, ClientError> {
        session_of(self.answer(format!("{}/sessions/open", self.prefix), codec::to_postcard(request))?)
    }

    /// Session `id`.
    pub fn session_status(&self, id: &str) -> Result<SessionStatus, ClientError> {
        session_of(self.read(format!("{}/sessions/{id}/status", self.prefix))?)
    }

    /// Close session `id`.
    pub fn close_session(&self, id: &str) -> Result<SessionStatus, ClientError> {
        session_of(self.answer(format!("{}/sessions/{id}/close", self.prefix), Vec::new())?)
    }

    /// Stored batches from `from_seq`, by query.
    pub fn batches(&self, id: &str, from_seq: u64) -> Result<Vec<SpikeBatch>, ClientError> {
        self.ask(format!("{}/jobs/{id}/batches", self.prefix), codec::to_postcard(&from_seq))?
            .iter()
            .map(|bytes| codec::from_postcard(bytes).map_err(|e| ClientError::Decode(e.to_string())))
            .collect()
    }
}

impl JobService for ZenohClient {
    fn submit(&self, submission: &Submission) -> Result<JobStatus, ClientError> {
        self.job(format!("{}/submit", self.prefix), codec::to_postcard(submission))
    }

    fn status(&self, id: &str) -> Result<JobStatus, ClientError> {
        job_of(self.read(format!("{}/jobs/{id}/status", self.prefix))?)
    }

    fn cancel(&self, id: &str) -> Result<JobStatus, ClientError> {
        self.job(format!("{}/jobs/{id}/cancel", self.prefix), Vec::new())
    }

    fn list(&self) -> Result<Vec<JobStatus>, ClientError> {
        match self.read(format!("{}/jobs", self.prefix))? {
            Answer::Jobs(list) => Ok(list),
            other => Err(ClientError::Decode(format!("expected a job list, got {other:?}"))),
        }
    }

    fn admin(&self, action: &str) -> Result<AdminState, ClientError> {
        match self.answer(format!("{}/admin/{action}", self.prefix), Vec::new())? {
            Answer::Admin(state) => Ok(state),
            other => Err(ClientError::Decode(format!("expected the admin state, got {other:?}"))),
        }
    }

    /// Results travel over HTTP; over zenoh the batches are the result's spikes.
    fn result(&self, _id: &str) -> Result<s2_proto::RunResult, ClientError> {
        Err(ClientError::Unsupported("results are fetched over HTTP"))
    }

    /// Every spike batch of the job from `from_seq`, in order, until it ends: live
    /// publications, with anything published before the subscription or lost on the way
    /// fetched by query (gaps are detected by sequence number).
    fn follow(&self, id: &str, from_seq: u64, on_batch: &mut dyn FnMut(SpikeBatch)) -> Result<(), ClientError> {
        // Publications are keyed by the job's owner, which its status names.
        let owner = self.status(id)?.owner;
        let key = publication_key(&self.prefix, &owner, id, Publication::Spikes);
        // A ring, not zenoh's default blocking channel: while this thread waits for a query's
        // reply, publications that fill a blocking channel would stall the session's receiving
        // thread, and with it the reply (the query then times out). Lost ones are queried again.
        let spikes = self
            .session
            .declare_subscriber(key)
            .with(zenoh::handlers::RingChannel::new(LIVE_BACKLOG))
            .wait()
            .map_err(transport)?;
        let mut next = from_seq;
        let mut deliver = |batch: SpikeBatch, next: &mut u64| {
            if batch.seq == *next {
                *next += 1;
                on_batch(batch);
            }
        };
        loop {
            for batch in self.batches(id, next)? {
                deliver(batch, &mut next);
            }
            if self.status(id)?.state.is_terminal() {
                for batch in self.batches(id, next)? {
                    deliver(batch, &mut next);
                }
                return Ok(());
            }
            // Live batches until one is out of order or a short pause; then check by query.
            while let Ok(Some(sample)) = spikes.recv_timeout(Duration::from_millis(25)) {
                let batch: SpikeBatch = decode_publication(&sample)?;
                if batch.seq != next {
                    break;
                }
                deliver(batch, &mut next);
            }
        }
    }
}

/// A live job seen from its owner: the lease it holds (a thread sends a `keep_alive` four times
/// a lease), the inputs it sends (numbered), and the spike batches and polar states it
/// receives. Dropping it stops the keep-alives, which ends the job with `lease_expired`.
pub struct LiveJob<'a> {
    client: &'a ZenohClient,
    /// The job's id.
    pub id: String,
    sender: Arc<InputSender>,
    keeper: Option<KeepAlive>,
    spikes: Ring,
    polar: Ring,
}

/// Sends a live job's inputs from any thread (see [`LiveJob::sender`]).
#[derive(Clone)]
pub struct LiveSender(Arc<InputSender>);

impl LiveSender {
    /// Send an input for `step` (`None`: the next step the job runs); returns its sequence number.
    pub fn send(&self, step: Option<u32>, input: LiveInput) -> Result<u64, ClientError> {
        self.0.send(step, input)
    }
}

/// What puts a live job's inputs: numbered from 0, with the owner's token attached (which is
/// what proves the owner, and so holds the lease).
struct InputSender {
    session: zenoh::Session,
    key: String,
    token: Vec<u8>,
    /// The next sequence number, held while a message is put: messages leave in their order, so
    /// the service counts no gap that is not one.
    next_seq: std::sync::Mutex<u64>,
}

impl InputSender {
    fn send(&self, step: Option<u32>, input: LiveInput) -> Result<u64, ClientError> {
        let mut next_seq = self.next_seq.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        let message = LiveMessage { seq: *next_seq, step, input };
        self.session
            .put(&self.key, codec::to_postcard(&message))
            .attachment(self.token.clone())
            .express(true)
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .wait()
            .map_err(transport)?;
        *next_seq += 1;
        Ok(message.seq)
    }
}

/// The thread that keeps a live job's lease, until it is dropped.
struct KeepAlive {
    stop: std::sync::mpsc::Sender<()>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl KeepAlive {
    fn start(sender: Arc<InputSender>, every: Duration) -> KeepAlive {
        let (stop, stopped) = std::sync::mpsc::channel::<()>();
        let thread = std::thread::spawn(move || {
            while let Err(std::sync::mpsc::RecvTimeoutError::Timeout) = stopped.recv_timeout(every) {
                // A put fails only on a closed session, which ends the lease anyway.
                let _ = sender.send(None, LiveInput::KeepAlive);
            }
        });
        KeepAlive { stop, thread: Some(thread) }
    }
}

impl Drop for KeepAlive {
    fn drop(&mut self) {
        let _ = self.stop.send(());
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// Publications a [`LiveJob`] keeps for its owner to read. A ring: an owner that reads slowly
/// (or not at all) loses the oldest ones — sequence numbers show the gap — and never stalls the
/// session, which would hold up its queries and the service's other publications.
const LIVE_BACKLOG: usize = 4096;

impl ZenohClient {
    /// Submit a live job (`submission.live` set) and hold its lease.
    pub fn start_live(&self, submission: &Submission) -> Result<LiveJob<'_>, ClientError> {
        let status = self.submit(submission)?;
        // Subscribers before the first keep-alive: the service starts the job once it hears the
        // owner, and the declarations reach it in order, so the first batch finds them there.
        let subscribe = |what| {
            let ring = zenoh::handlers::RingChannel::new(LIVE_BACKLOG);
            let key = publication_key(&self.prefix, &status.owner, &status.id, what);
            self.session.declare_subscriber(key).with(ring).wait().map_err(transport)
        };
        let (spikes, polar) = (subscribe(Publication::Spikes)?, subscribe(Publication::Polar)?);
        let sender = Arc::new(InputSender {
            session: self.session.clone(),
            key: s2_proto::zenoh_api::input_key(&self.prefix, &status.id),
            token: self.token.clone(),
            next_seq: std::sync::Mutex::new(0),
        });
        sender.send(None, LiveInput::KeepAlive)?;
        let every = submission.live.clone().unwrap_or_default().keep_alive_every();
        let keeper = Some(KeepAlive::start(sender.clone(), every));
        Ok(LiveJob { client: self, id: status.id, sender, keeper, spikes, polar })
    }
}

type Ring = zenoh::pubsub::Subscriber<zenoh::handlers::RingChannelHandler<zenoh::sample::Sample>>;

/// A publication in its own encoding: a job submitted from another language publishes JSON.
fn decode_publication<T: serde::de::DeserializeOwned>(sample: &zenoh::sample::Sample) -> Result<T, ClientError> {
    s2_proto::codec::PayloadEncoding::from_mime(&sample.encoding().to_string())
        .decode(&sample.payload().to_bytes())
        .map_err(|e| ClientError::Decode(e.to_string()))
}

/// The next publication of `ring` decoded, or `None` when nothing came within `timeout`.
fn next<T: serde::de::DeserializeOwned>(ring: &Ring, timeout: Duration) -> Result<Option<T>, ClientError> {
    match ring.recv_timeout(timeout) {
        Ok(Some(sample)) => decode_publication(&sample).map(Some),
        Ok(None) | Err(_) => Ok(None),
    }
}

impl LiveJob<'_> {
    /// Send an input for `step` (`None`: the next step the job runs); returns its sequence number.
    pub fn send(&mut self, step: Option<u32>, input: LiveInput) -> Result<u64, ClientError> {
        self.sender.send(step, input)
    }

    /// A sender of the job's inputs for other threads (a ROS 2 bridge's callbacks), numbered in
    /// the same sequence as [`LiveJob::send`]'s.
    pub fn sender(&self) -> LiveSender {
        LiveSender(self.sender.clone())
    }

    /// Leave the next `count` sequence numbers unused, as a robot that lost inputs on its own
    /// side would: the service counts them in the job's `input_gaps`.
    pub fn skip_seq(&mut self, count: u64) {
        *self.sender.next_seq.lock().unwrap_or_else(std::sync::PoisonError::into_inner) += count;
    }

    /// Stop holding the lease (as dropping the job does): with no more inputs the job ends
    /// `lease_expired` within its lease.
    pub fn release(&mut self) {
        self.keeper = None;
    }

    /// The next spike batch published, waiting at most `timeout`.
    pub fn next_batch(&self, timeout: Duration) -> Result<Option<SpikeBatch>, ClientError> {
        next(&self.spikes, timeout)
    }

    /// The next polar state published (a sequence-generator job), waiting at most `timeout`.
    pub fn next_polar(&self, timeout: Duration) -> Result<Option<PolarState>, ClientError> {
        next(&self.polar, timeout)
    }

    /// The job's current status, by query.
    pub fn status(&self) -> Result<JobStatus, ClientError> {
        self.client.status(&self.id)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zenoh_errors_lose_their_source_locations_and_keep_their_words() {
        let message = "Unable to connect to any of [tcp/127.0.0.1:9]! at /home/u/.cargo/registry/src/x/zenoh-1.10.2/src/net/runtime/orchestrator.rs:342. - Caused by refused at src/a.rs:7.";
        assert_eq!(
            without_source_locations(message),
            "Unable to connect to any of [tcp/127.0.0.1:9]! - Caused by refused"
        );
        assert_eq!(without_source_locations("meet at noon: 12:30"), "meet at noon: 12:30");
    }
}
