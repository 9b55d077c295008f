//! Encoding and decoding of jobs and results: JSON for people and HTTP, postcard for the wire.

use crate::job::{Job, FORMAT_VERSION};
use serde::{de::DeserializeOwned, Serialize};

/// Why a job or result could not be decoded.
#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    /// The text is not valid JSON for the expected type (syntax, unknown or missing field).
    #[error("invalid JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// The bytes are not a valid postcard encoding of the expected type.
    #[error("invalid postcard: {0}")]
    Postcard(#[from] postcard::Error),
    /// The job declares a `format` version other than the one this build reads.
    #[error("format: {got} is not supported (this build reads format {expected})")]
    UnsupportedFormat {
        /// The `format` the job declares.
        got: u32,
        /// The format this build reads, `FORMAT_VERSION`.
        expected: u32,
    },
}

/// Parse a job from JSON. The format version is checked first so that a job from a newer
/// release gets a version error rather than a confusing field error.
pub fn job_from_json(text: &str) -> Result<Job, CodecError> {
    #[derive(serde::Deserialize)]
    struct Version {
        format: Option<u32>,
    }
    if let Ok(Version { format: Some(got) }) = serde_json::from_str::<Version>(text) {
        if got != FORMAT_VERSION {
            return Err(CodecError::UnsupportedFormat { got, expected: FORMAT_VERSION });
        }
    }
    Ok(serde_json::from_str(text)?)
}

/// Encode a value as compact, single-line JSON.
pub fn to_json<T: Serialize>(value: &T) -> String {
    serde_json::to_string(value).expect("job types serialise to JSON")
}

/// Encode a value as indented JSON, for files that people read.
pub fn to_json_pretty<T: Serialize>(value: &T) -> String {
    serde_json::to_string_pretty(value).expect("job types serialise to JSON")
}

/// Decode a value from JSON; unlike `job_from_json`, no format version is checked first.
pub fn from_json<T: DeserializeOwned>(text: &str) -> Result<T, CodecError> {
    Ok(serde_json::from_str(text)?)
}

/// Encode a value as postcard bytes, the compact binary form used on zenoh and the board path.
pub fn to_postcard<T: Serialize>(value: &T) -> Vec<u8> {
    postcard::to_allocvec(value).expect("job types serialise to postcard")
}

/// Decode a value from postcard bytes.
pub fn from_postcard<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, CodecError> {
    Ok(postcard::from_bytes(bytes)?)
}
