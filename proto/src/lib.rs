//! `s2-proto`: the s2gate job format, its validation and codecs, and the neuron arithmetic that
//! every engine shares. Light on purpose (serde, postcard, serde_json, thiserror): robots and
//! other clients depend on it.
//!
//! The model's exact semantics are specified in `proto/MODEL.md`.
//!
//! A job read from JSON and validated; a bad one is refused naming its field:
//!
//! ```
//! let job = s2_proto::codec::job_from_json(r#"{
//!   "format": 1,
//!   "network": {
//!     "populations": [
//!       {"name": "in", "size": 1, "model": "spike_source"},
//!       {"name": "out", "size": 1, "model": "lif", "params": {"theta": 1.0, "beta": 0.5}}
//!     ],
//!     "projections": [
//!       {"pre": "in", "post": "out", "receptor": "exc", "connector": {"one_to_one": {"weight": 2}}}
//!     ]
//!   },
//!   "stimulus": [{"population": "in", "generators": [{"times": [{"neuron": 0, "steps": [3]}]}]}],
//!   "run": {"steps": 10}
//! }"#).unwrap();
//! let valid = s2_proto::validate(&job, &s2_proto::Limits::default()).unwrap();
//! assert_eq!(valid.network.populations[1].name, "out");
//!
//! let mut bad = job.clone();
//! bad.network.populations[1].size = 0;
//! let errors = s2_proto::validate(&bad, &s2_proto::Limits::default()).unwrap_err();
//! assert_eq!(errors.errors[0].path, "network.populations[1].size");
//! ```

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
