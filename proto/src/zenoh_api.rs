//! Payloads of the services' zenoh API (postcard-encoded); the key expressions are listed in
//! `services/core/ZENOH_API.md`. Only types live here, so robots need no zenoh to decode them.

use crate::service::{AdminState, ApiError, JobStatus};
use serde::{Deserialize, Serialize};

/// The reply to a zenoh query of a service.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Answer {
    Job(JobStatus),
    Jobs(Vec<JobStatus>),
    Admin(AdminState),
    Error(ApiError),
}
