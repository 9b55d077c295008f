//! Encoding and decoding of jobs and results: JSON for people and HTTP, postcard for the wire.

use crate::job::{Job, FORMAT_VERSION};
use serde::{de::DeserializeOwned, Serialize};

#[derive(Debug, thiserror::Error)]
pub enum CodecError {
    #[error("invalid JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error("invalid postcard: {0}")]
    Postcard(#[from] postcard::Error),
    #[error("format: {got} is not supported (this build reads format {expected})")]
    UnsupportedFormat { got: u32, expected: u32 },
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

pub fn to_json<T: Serialize>(value: &T) -> String {
    serde_json::to_string(value).expect("job types serialise to JSON")
}

pub fn to_json_pretty<T: Serialize>(value: &T) -> String {
    serde_json::to_string_pretty(value).expect("job types serialise to JSON")
}

pub fn from_json<T: DeserializeOwned>(text: &str) -> Result<T, CodecError> {
    Ok(serde_json::from_str(text)?)
}

pub fn to_postcard<T: Serialize>(value: &T) -> Vec<u8> {
    postcard::to_allocvec(value).expect("job types serialise to postcard")
}

pub fn from_postcard<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, CodecError> {
    Ok(postcard::from_bytes(bytes)?)
}
