//! Why a request of the service API was refused, and its wire form ([`ApiError`]), the same
//! over HTTP and zenoh.

use crate::store::StoreError;
use s2_proto::service::{ApiError, ErrorCode, JobState};
use s2_proto::SpecErrors;

/// Why a request of the service API was refused. [`ServiceError::api`] gives its wire form.
#[derive(Debug, thiserror::Error)]
pub enum ServiceError {
    /// The job spec is invalid.
    #[error("invalid job:\n{0}")]
    Invalid(SpecErrors),
    /// A quota of the owner (named) would be exceeded.
    #[error("{quota} exceeded: {message}")]
    Quota {
        /// The quota's name, as the config files write it.
        quota: &'static str,
        /// What was used and when it refills.
        message: String,
    },
    /// A user asked for a priority beyond what users may give.
    #[error("priority {priority} is beyond what users may give (-{max} to {max}); admins may give any")]
    Priority {
        /// The priority asked for.
        priority: i32,
        /// `max_user_priority`.
        max: i32,
    },
    /// The service runs no jobs of this target.
    #[error("this service does not run {0} jobs")]
    WrongTarget(String),
    /// New submissions are refused until an admin resumes the service.
    #[error("the service is draining: it takes no new jobs until an admin resumes it")]
    Draining,
    /// No such job; also the answer for another user's job, so that job ids do not leak.
    #[error("no job {0}")]
    NotFound(String),
    /// No such admin action.
    #[error("no admin action {0:?}")]
    NoSuchAction(String),
    /// The job has already ended.
    #[error("job {id} has already ended ({})", state.name())]
    Ended {
        /// The job.
        id: String,
        /// Its terminal state.
        state: JobState,
    },
    /// The job has no result (yet).
    #[error("job {id} is {}; its result exists once it has completed", state.name())]
    NotCompleted {
        /// The job.
        id: String,
        /// Its state now.
        state: JobState,
    },
    /// An admin submitted for an owner whose name cannot be a user's.
    #[error("owner {owner:?}: {error}")]
    BadOwner {
        /// The owner asked for.
        owner: String,
        /// What is wrong with the name.
        error: s2_proto::zenoh_api::UserNameError,
    },
    /// The request needs the admin role.
    #[error("{0} needs the admin role")]
    Forbidden(String),
    /// Live input for a job that is not a queued or running live job.
    #[error("job {0} is not a live job that is queued or running")]
    NotLive(String),
    /// Live settings the job cannot honour (the message names the field).
    #[error("invalid live settings: {0}")]
    InvalidLive(String),
    /// No runner here runs live jobs of this target.
    #[error("live jobs do not run on target {0} here: submit them with target sim or any")]
    LiveUnsupported(String),
    /// The submission's idempotency key is not one (the message says why).
    #[error("idempotency_key: {0}")]
    BadIdempotencyKey(String),
    /// The submission's idempotency key was used with another job.
    #[error("idempotency key {key:?} was used with another job ({id}): a new job needs a new key")]
    IdempotencyConflict {
        /// The key.
        key: String,
        /// The job submitted with it.
        id: String,
    },
    /// A map request's board is not a board kind, or is missing where the service has none.
    #[error("board: {0}")]
    BadBoard(String),
    /// The job does not fit the board it was mapped onto.
    #[error("{error}")]
    DoesNotFit {
        /// Why, from the mapper.
        error: s2_board::mapper::MapError,
        /// The path of the population it names (`job.network.populations[2]`), if it names one.
        field: Option<String>,
    },
    /// No such session; also the answer for another user's session.
    #[error("no session {0}")]
    NoSession(String),
    /// A run submitted in a session that has closed or is closing.
    #[error("session {0} has closed or is closing: open a new one")]
    SessionClosed(String),
    /// A session's request asks what the service does not allow (the field is named).
    #[error("{field}: {message}")]
    BadSession {
        /// The field of the request.
        field: &'static str,
        /// What is wrong with it.
        message: String,
    },
    /// The job store failed.
    #[error(transparent)]
    Store(#[from] StoreError),
}

impl ServiceError {
    /// The refusal's code.
    pub fn code(&self) -> ErrorCode {
        match self {
            ServiceError::Invalid(_) | ServiceError::InvalidLive(_) => ErrorCode::InvalidJob,
            ServiceError::Quota { .. } => ErrorCode::QuotaExceeded,
            ServiceError::WrongTarget(_) | ServiceError::LiveUnsupported(_) => ErrorCode::WrongTarget,
            ServiceError::Draining => ErrorCode::Draining,
            ServiceError::BadOwner { .. }
            | ServiceError::BadIdempotencyKey(_)
            | ServiceError::BadBoard(_)
            | ServiceError::BadSession { .. } => ErrorCode::BadRequest,
            ServiceError::DoesNotFit { .. } => ErrorCode::DoesNotFit,
            ServiceError::IdempotencyConflict { .. } => ErrorCode::IdempotencyConflict,
            ServiceError::NotFound(_) | ServiceError::NoSuchAction(_) | ServiceError::NoSession(_) => {
                ErrorCode::NotFound
            }
            ServiceError::Ended { .. } | ServiceError::SessionClosed(_) => ErrorCode::AlreadyEnded,
            ServiceError::NotCompleted { .. } => ErrorCode::NotCompleted,
            ServiceError::Forbidden(_) | ServiceError::Priority { .. } => ErrorCode::Forbidden,
            ServiceError::NotLive(_) => ErrorCode::NotLive,
            ServiceError::Store(_) => ErrorCode::Internal,
        }
    }

    /// The error as the APIs send it: a code, the message, and the field it concerns.
    pub fn api(&self) -> ApiError {
        let field = match self {
            ServiceError::Invalid(errors) => errors.errors.first().map(|e| format!("job.{}", e.path)),
            ServiceError::Quota { quota, .. } => Some(quota.to_string()),
            ServiceError::WrongTarget(_) | ServiceError::LiveUnsupported(_) => Some("target".into()),
            ServiceError::InvalidLive(_) => Some("live".into()),
            ServiceError::Priority { .. } => Some("priority".into()),
            ServiceError::BadOwner { .. } => Some("owner".into()),
            ServiceError::BadBoard(_) => Some("board".into()),
            ServiceError::DoesNotFit { field, .. } => field.clone(),
            ServiceError::NoSession(_) | ServiceError::SessionClosed(_) => Some("session".into()),
            ServiceError::BadSession { field, .. } => Some((*field).into()),
            ServiceError::BadIdempotencyKey(_) | ServiceError::IdempotencyConflict { .. } => {
                Some("idempotency_key".into())
            }
            _ => None,
        };
        let message = match self {
            ServiceError::Quota { message, .. } => message.clone(),
            other => other.to_string(),
        };
        ApiError { code: self.code(), message, field }
    }
}
