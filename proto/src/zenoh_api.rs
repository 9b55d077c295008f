//! Payloads of the services' zenoh API (postcard or JSON, [`crate::codec::PayloadEncoding`]); the key
//! expressions are listed in `services/core/ZENOH_API.md`. Only types live here, so robots need
//! no zenoh to decode them.

use crate::service::{AdminState, ApiError, JobStatus};
use serde::{Deserialize, Serialize};

/// The reply to a zenoh query of a service.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Answer {
    /// Status of one job: the answer to a submit, status or cancel query (boxed: a status is
    /// far larger than the other answers).
    Job(Box<JobStatus>),
    /// Status of every job the caller may see (an admin: all jobs).
    Jobs(Vec<JobStatus>),
    /// The service's admin state after an admin action.
    Admin(AdminState),
    /// The query was refused.
    Error(ApiError),
    /// One session: the answer to a session's open, status or close query.
    Session(Box<crate::service::SessionStatus>),
    /// The sessions the caller may see.
    Sessions(Vec<crate::service::SessionStatus>),
}

/// What a service publishes of a job.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Publication {
    /// `JobStatus` at every state change, and each second of a live run.
    Events,
    /// `SpikeBatch`es, sequence numbers 0, 1, 2, …
    Spikes,
    /// `PolarState`s of a live sequence generator, one per batch.
    Polar,
}

impl Publication {
    /// The last chunk of the publication's key.
    pub fn leaf(self) -> &'static str {
        match self {
            Publication::Events => "events",
            Publication::Spikes => "spikes",
            Publication::Polar => "polar",
        }
    }
}

/// The key that a service under `prefix` publishes `what` of job `id` of `owner` under:
/// `PREFIX/owners/OWNER/jobs/ID/LEAF`. The owner is in the key so that a zenoh router's access
/// control can let each user hear only their own jobs (`s2/*/owners/ada/**`); owner names are
/// key-safe ([`check_user_name`]).
pub fn publication_key(prefix: &str, owner: &str, id: &str, what: Publication) -> String {
    format!("{prefix}/owners/{owner}/jobs/{id}/{}", what.leaf())
}

/// The key a live job's inputs are put on: `PREFIX/jobs/ID/input`, each with its sender's token
/// attached. No key of the API carries a secret: key expressions are what a router's access
/// control shows to those who may ask for liveliness or declare subscribers.
pub fn input_key(prefix: &str, id: &str) -> String {
    format!("{prefix}/jobs/{id}/input")
}

/// Longest user name, in bytes.
pub const MAX_USER_NAME: usize = 64;

/// Why a name cannot be a user's.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum UserNameError {
    /// The name is empty.
    #[error("a user name cannot be empty")]
    Empty,
    /// The name is longer than [`MAX_USER_NAME`] bytes.
    #[error("a user name has at most {MAX_USER_NAME} bytes")]
    TooLong,
    /// The name holds a character outside the allowed set.
    #[error("a user name holds only ASCII letters, digits and . _ - @ + (found {0:?})")]
    Character(char),
}

/// Whether `name` may be a user's: 1 to [`MAX_USER_NAME`] bytes of ASCII letters, digits and
/// `. _ - @ +`. User names are chunks of zenoh keys ([`publication_key`]), where `/`, `*`, `$`,
/// `?` and `#` have meanings of their own.
pub fn check_user_name(name: &str) -> Result<(), UserNameError> {
    if name.is_empty() {
        return Err(UserNameError::Empty);
    }
    if name.len() > MAX_USER_NAME {
        return Err(UserNameError::TooLong);
    }
    match name.chars().find(|c| !(c.is_ascii_alphanumeric() || "._-@+".contains(*c))) {
        Some(c) => Err(UserNameError::Character(c)),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{self, PayloadEncoding};

    #[test]
    fn payloads_round_trip_in_both_encodings_and_json_is_chosen_by_its_mime_type() {
        let answer = Answer::Error(ApiError::new(crate::service::ErrorCode::NotFound, "no such job"));
        for encoding in [PayloadEncoding::Postcard, PayloadEncoding::Json] {
            assert_eq!(encoding.decode::<Answer>(&encoding.encode(&answer)).unwrap(), answer);
            assert_eq!(PayloadEncoding::from_mime(encoding.mime().unwrap_or("zenoh/bytes")), encoding);
            assert_eq!(PayloadEncoding::parse(encoding.name()), Some(encoding));
            assert_eq!(codec::to_json(&encoding), format!("\"{}\"", encoding.name()));
        }
        let json = String::from_utf8(PayloadEncoding::Json.encode(&answer)).unwrap();
        assert!(json.starts_with(r#"{"error":{"code":"not_found""#), "{json}");
        assert_eq!(PayloadEncoding::from_mime("application/json;charset=utf-8"), PayloadEncoding::Json);
        assert_eq!(PayloadEncoding::from_mime("application/x-postcard"), PayloadEncoding::Postcard);
        let error = PayloadEncoding::Json.decode::<u64>(b"\"seven\"").unwrap_err();
        assert!(error.to_string().contains("expected u64"), "{error}");
        assert!(PayloadEncoding::Json.decode::<String>(b"\"\xff\"").is_err(), "not UTF-8: refused, not patched");
    }

    #[test]
    fn publications_are_keyed_by_owner_and_only_key_safe_names_are_user_names() {
        assert_eq!(publication_key("s2/sim", "ada", "j1", Publication::Spikes), "s2/sim/owners/ada/jobs/j1/spikes");
        for good in ["ada", "ada.lovelace@lab", "arm-robot_2", "x+y", &"a".repeat(MAX_USER_NAME)] {
            assert_eq!(check_user_name(good), Ok(()), "{good}");
        }
        assert_eq!(check_user_name(""), Err(UserNameError::Empty));
        assert_eq!(check_user_name(&"a".repeat(MAX_USER_NAME + 1)), Err(UserNameError::TooLong));
        for (bad, c) in [("a/b", '/'), ("*", '*'), ("$ad", '$'), ("a?", '?'), ("#", '#'), ("ad a", ' '), ("adé", 'é')]
        {
            assert_eq!(check_user_name(bad), Err(UserNameError::Character(c)), "{bad}");
        }
    }
}
