//! `s2-proto`: the s2gate job format, its validation and codecs, and the neuron arithmetic that
//! every engine shares. Light on purpose (serde, postcard, serde_json, thiserror): robots and
//! other clients depend on it.
//!
//! The model's exact semantics are specified in `proto/MODEL.md`.

pub mod codec;
pub mod exact_f32;
pub mod job;
pub mod live;
pub mod mapping;
pub mod model;
pub mod per_neuron;
pub mod results;
pub mod service;
pub mod validate;
mod whole_numbers;
pub mod zenoh_api;

pub use job::*;
pub use per_neuron::PerNeuron;
pub use results::*;
pub use validate::{
    validate, validate_owned, validate_parts, validate_stimulus, Limits, Problem, SpecError, SpecErrors, ValidJob,
};
