//! `s2-client`: talk to the s2gate services from scripts and robots, over HTTP ([`HttpClient`])
//! or, with the feature `zenoh`, zenoh (`ZenohClient`, live jobs). Both are blocking and give the
//! same answers.
//!
//! ```no_run
//! use s2_client::{HttpClient, JobService};
//! use s2_proto::service::{Submission, Target};
//!
//! let client = HttpClient::new("http://127.0.0.1:8080").with_token("TOKEN");
//! let job = s2_proto::codec::job_from_json(&std::fs::read_to_string("examples/wta5.json")?)?;
//! let status = client.submit(&Submission::new(Target::Sim, job))?;
//! client.follow(&status.id, 0, &mut |batch| println!("{} spikes", batch.spikes.len()))?;
//! println!("{} spikes in all", client.result(&status.id)?.summary.total_spikes);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod http;
pub mod token;
#[cfg(feature = "zenoh")]
mod zenoh_client;

pub use http::HttpClient;
#[cfg(feature = "zenoh")]
pub use zenoh_client::{session_config, LiveJob, LiveSender, ZenohClient};

use s2_proto::service::{AdminState, ApiError, JobStatus, Submission};
use s2_proto::{RunResult, SpikeBatch};

/// One service's job API, whichever way it is reached. Every call carries the client's token.
pub trait JobService {
    /// Submit a job; it is durable when this returns.
    fn submit(&self, submission: &Submission) -> Result<JobStatus, ClientError>;
    /// The job's current status.
    fn status(&self, id: &str) -> Result<JobStatus, ClientError>;
    /// Cancel a queued or running job; returns its status after the request.
    fn cancel(&self, id: &str) -> Result<JobStatus, ClientError>;
    /// The caller's jobs (an admin's: everyone's).
    fn list(&self) -> Result<Vec<JobStatus>, ClientError>;
    /// A completed job's result.
    fn result(&self, id: &str) -> Result<RunResult, ClientError>;
    /// An admin action: `state`, `pause`, `resume`, `drain`, `quarantine` or `release`.
    fn admin(&self, action: &str) -> Result<AdminState, ClientError>;
    /// Every spike batch of the job from `from_seq`, in order, until the job ends.
    fn follow(&self, id: &str, from_seq: u64, on_batch: &mut dyn FnMut(SpikeBatch)) -> Result<(), ClientError>;
}

/// Why a call of the job API failed.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The service answered with an error.
    #[error("{}{} {}", .0.code, .0.field.as_ref().map(|f| format!(" ({f})")).unwrap_or_default(), .0.message)]
    Api(ApiError),
    /// The request or its answer did not get through (connection, zenoh, or an HTTP
    /// error without an API error body); holds the message.
    #[error("{0}")]
    Transport(String),
    /// No service answered a zenoh query at all (not even with a refusal or a timeout): no
    /// queryable could be reached for `key` at that moment.
    #[error("no answer from {key}")]
    NoAnswer {
        /// The key expression asked.
        key: String,
    },
    /// The answer could not be decoded, or was not what the call expects; holds the message.
    #[error("cannot decode the answer: {0}")]
    Decode(String),
    /// A spike stream skipped batches.
    #[error("spike stream skipped from batch {expected} to {got}")]
    Gap {
        /// Sequence number of the batch expected next.
        expected: u64,
        /// Sequence number of the batch that came instead.
        got: u64,
    },
    /// The call is not offered over this transport; holds the reason.
    #[error("{0}")]
    Unsupported(&'static str),
}
