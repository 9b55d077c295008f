//! `s2-engine`: CPU engines for s2gate jobs.
//!
//! - [`ReferenceEngine`]: the plainest reading of `proto/MODEL.md`; the oracle in tests.
//! - [`FastEngine`]: event-driven, structure-of-arrays, structured connectors kept structured;
//!   small networks in one whole-network loop.
//! - [`BatchEngine`]: many copies of one network with different stimuli, sharing connectivity.
//!
//! All engines step through the same [`Engine`] trait and are recorded by the same driver,
//! [`run`], so their results are comparable spike for spike and bit for bit:
//!
//! ```
//! use s2_engine::{run, FastEngine, ReferenceEngine};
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
//! let fast = run(&mut FastEngine::new(&valid), &job);
//! let reference = run(&mut ReferenceEngine::new(&valid), &job);
//! assert_eq!(fast.batches, reference.batches);
//! // The source fires at step 3; its weight 2 reaches the threshold of 1 at step 4.
//! let spikes: Vec<_> = fast.batches.iter().flat_map(|b| &b.spikes).map(|s| (s.population, s.step)).collect();
//! assert_eq!(spikes, [(0, 3), (1, 4)]);
//! ```

mod batch;
mod block;
#[cfg(test)]
mod codec_properties;
#[cfg(test)]
mod equivalence_tests;
mod fast;
mod lanes;
mod record;
mod reference;
pub mod seqgen;
mod sources;
#[cfg(any(test, feature = "testgen"))]
pub mod testgen;
mod whole;

pub use batch::BatchEngine;
pub use fast::{FastEngine, LiveError};
pub use record::{run, run_with, Observer};
pub use reference::ReferenceEngine;
pub use sources::SourceGenerator;

use s2_proto::Network;

/// Where each population's neurons sit in the engine-wide numbering ("global ids").
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    /// Population names, in the network's order.
    pub names: Vec<String>,
    /// `offsets[p]` is the global id of neuron 0 of population `p`; one extra entry at the end.
    pub offsets: Vec<u32>,
}

impl Layout {
    /// The layout of `network`: its populations numbered one after another, in order.
    pub fn of(network: &Network) -> Layout {
        let mut offsets = vec![0u32];
        for pop in &network.populations {
            offsets.push(offsets.last().unwrap() + pop.size);
        }
        Layout { names: network.populations.iter().map(|p| p.name.clone()).collect(), offsets }
    }

    /// Number of neurons in all populations together.
    pub fn total(&self) -> u32 {
        *self.offsets.last().unwrap()
    }

    /// Number of neurons of the population with index `population`.
    pub fn size(&self, population: usize) -> u32 {
        self.offsets[population + 1] - self.offsets[population]
    }
}

/// One simulation, stepped one step at a time.
pub trait Engine: Send {
    /// Short name of the engine (`reference`, `fast`), as messages show it.
    fn name(&self) -> &'static str;
    /// Advance by one step.
    fn step(&mut self);
    /// Global ids of the neurons that fired in the last step, ascending.
    fn fired(&self) -> &[u32];
    /// Membrane voltage of a neuron after the last step.
    fn voltage(&self, population: usize, neuron: u32) -> f32;
    /// Apply a live input for a step that has not run yet (MODEL.md, "Live inputs").
    fn apply(&mut self, _input: &s2_proto::live::Applied) -> Result<(), LiveError> {
        Err(LiveError::Unsupported(self.name()))
    }
}

/// Why an engine could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EngineError {
    /// The job failed validation; holds every error found.
    #[error("invalid job:\n{0}")]
    Invalid(#[from] s2_proto::SpecErrors),
}

/// Which engine to run a job on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EngineKind {
    /// The reference engine (`ReferenceEngine`): plain and slow, the oracle in tests.
    Reference,
    /// The fast engine (`FastEngine`): event-driven; the simulation service's and the CLI's default.
    Fast,
}

/// Build the engine of `kind` for `job`.
pub fn build(kind: EngineKind, job: &s2_proto::ValidJob) -> Box<dyn Engine> {
    match kind {
        EngineKind::Reference => Box::new(ReferenceEngine::new(job)),
        EngineKind::Fast => Box::new(FastEngine::new(job)),
    }
}
