//! Payloads of the services' zenoh API (postcard-encoded); the key expressions are listed in
//! `services/core/ZENOH_API.md`. Only types live here, so robots need no zenoh to decode them.

use crate::service::{AdminState, ApiError, JobStatus};
use serde::{Deserialize, Serialize};

/// The reply to a zenoh query of a service.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Answer {
    /// Status of one job: the answer to a submit, status or cancel query.
    Job(JobStatus),
    /// Status of every job the caller may see (an admin: all jobs).
    Jobs(Vec<JobStatus>),
    /// The service's admin state after an admin action.
    Admin(AdminState),
    /// The query was refused.
    Error(ApiError),
}
