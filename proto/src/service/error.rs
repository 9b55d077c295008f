//! The services' refusals: one code per kind of refusal, and the error body that carries it.

use serde::{Deserialize, Serialize};

/// What kind of refusal an [`ApiError`] is; HTTP answers map each to one status code.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum ErrorCode {
    /// The job spec (or its live settings) is invalid; `field` names the first bad field.
    InvalidJob,
    /// The service does not run the requested target.
    WrongTarget,
    /// The request could not be read (undecodable body, unknown query value or request).
    BadRequest,
    /// No token, or an unknown one.
    Unauthorized,
    /// The caller's role does not allow the request.
    Forbidden,
    /// No such job (also for another user's job), admin action or route.
    NotFound,
    /// The route does not take the request's method.
    MethodNotAllowed,
    /// The job has already ended.
    AlreadyEnded,
    /// The job has not completed, so it has no result.
    NotCompleted,
    /// The submission's idempotency key was used before with another job.
    IdempotencyConflict,
    /// The job is not a live job that is queued or running.
    NotLive,
    /// A quota of the owner would be exceeded; `field` names the quota.
    QuotaExceeded,
    /// The request body is too large.
    TooLarge,
    /// The service takes no new jobs until an admin resumes it.
    Draining,
    /// The request took too long.
    Timeout,
    /// The job does not fit the board (`POST /v1/map`); `field` names the population that
    /// does not, where one does not.
    DoesNotFit,
    /// The service failed to do what it should have.
    Internal,
}

impl ErrorCode {
    /// The code as it is written on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            ErrorCode::InvalidJob => "invalid_job",
            ErrorCode::WrongTarget => "wrong_target",
            ErrorCode::BadRequest => "bad_request",
            ErrorCode::Unauthorized => "unauthorized",
            ErrorCode::Forbidden => "forbidden",
            ErrorCode::NotFound => "not_found",
            ErrorCode::MethodNotAllowed => "method_not_allowed",
            ErrorCode::AlreadyEnded => "already_ended",
            ErrorCode::NotCompleted => "not_completed",
            ErrorCode::IdempotencyConflict => "idempotency_conflict",
            ErrorCode::NotLive => "not_live",
            ErrorCode::QuotaExceeded => "quota_exceeded",
            ErrorCode::TooLarge => "too_large",
            ErrorCode::Draining => "draining",
            ErrorCode::Timeout => "timeout",
            ErrorCode::DoesNotFit => "does_not_fit",
            ErrorCode::Internal => "internal",
        }
    }

    /// The HTTP status code of a refusal with this code.
    pub fn http_status(self) -> u16 {
        match self {
            ErrorCode::InvalidJob | ErrorCode::WrongTarget | ErrorCode::BadRequest => 400,
            ErrorCode::Unauthorized => 401,
            ErrorCode::Forbidden => 403,
            ErrorCode::NotFound => 404,
            ErrorCode::MethodNotAllowed => 405,
            ErrorCode::Timeout => 408,
            ErrorCode::AlreadyEnded | ErrorCode::NotCompleted | ErrorCode::NotLive | ErrorCode::IdempotencyConflict => {
                409
            }
            ErrorCode::TooLarge => 413,
            ErrorCode::DoesNotFit => 422,
            ErrorCode::QuotaExceeded => 429,
            ErrorCode::Internal => 500,
            ErrorCode::Draining => 503,
        }
    }
}

impl std::fmt::Display for ErrorCode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl PartialEq<str> for ErrorCode {
    fn eq(&self, other: &str) -> bool {
        self.as_str() == other
    }
}

impl PartialEq<&str> for ErrorCode {
    fn eq(&self, other: &&str) -> bool {
        self.as_str() == *other
    }
}

/// An error of the service API: a code, a message and, for a bad spec, the field path.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct ApiError {
    /// What kind of refusal this is.
    pub code: ErrorCode,
    /// Human-readable explanation.
    pub message: String,
    /// For `invalid_job`, the path of the bad field (e.g. `network.populations[2].size`); for
    /// `quota_exceeded`, the quota.
    #[serde(default)]
    pub field: Option<String>,
}

impl ApiError {
    /// A refusal that concerns no particular field.
    pub fn new(code: ErrorCode, message: impl Into<String>) -> ApiError {
        ApiError { code, message: message.into(), field: None }
    }

    /// A request body that does not decode: `bad_request`, with the path of the field where
    /// decoding failed.
    pub fn undecodable(error: &crate::codec::CodecError) -> ApiError {
        ApiError { code: ErrorCode::BadRequest, message: error.to_string(), field: error.path().map(String::from) }
    }
}
