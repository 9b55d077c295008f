//! `s2-client`: talk to the s2gate services from scripts and robots, over HTTP ([`HttpClient`])
//! or zenoh ([`ZenohClient`]). Both are blocking and give the same answers.

mod http;
mod zenoh_client;

pub use http::HttpClient;
pub use zenoh_client::ZenohClient;

use s2_proto::service::ApiError;

#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The service answered with an error.
    #[error("{}{} {}", .0.code, .0.field.as_ref().map(|f| format!(" ({f})")).unwrap_or_default(), .0.message)]
    Api(ApiError),
    #[error("{0}")]
    Transport(String),
    #[error("cannot decode the answer: {0}")]
    Decode(String),
    #[error("spike stream skipped from batch {expected} to {got}")]
    Gap { expected: u64, got: u64 },
}
