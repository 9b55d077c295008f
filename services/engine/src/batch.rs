//! The batch engine: M independent copies of one network, each with its own stimulus, sharing
//! one compiled topology (parameters and connectivity), stepped in parallel across cores.

use crate::fast::{FastEngine, Topology};
use crate::{record, EngineError};
use s2_proto::{validate_parts, Job, Limits, Network, RunResult, RunSettings, SourceStimulus, FORMAT_VERSION};
use std::sync::Arc;

/// Independent copies of one network, each with its own stimulus, sharing one compiled
/// topology and run in parallel.
pub struct BatchEngine {
    /// The network and run settings, with no stimulus: what the recorder reads.
    template: Job,
    copies: Vec<FastEngine>,
}

impl BatchEngine {
    /// One copy per entry of `stimuli`. Each copy is validated as a job of its own.
    pub fn new(
        network: &Network,
        stimuli: &[Vec<SourceStimulus>],
        run: &RunSettings,
        limits: &Limits,
    ) -> Result<Self, EngineError> {
        for stimulus in stimuli {
            validate_parts(network, stimulus, run, limits)?;
        }
        let topology = Arc::new(Topology::compile(network, &[]));
        let copies = stimuli.iter().map(|s| FastEngine::with_topology(topology.clone(), s)).collect();
        let template = Job {
            format: FORMAT_VERSION,
            name: String::new(),
            network: network.clone(),
            stimulus: Vec::new(),
            run: run.clone(),
            placement: Vec::new(),
            currents: Vec::new(),
        };
        Ok(BatchEngine { template, copies })
    }

    /// Number of copies: one per stimulus given to `new`.
    pub fn copies(&self) -> usize {
        self.copies.len()
    }

    /// Run every copy for the run's step count on up to `threads` threads; results in copy order.
    pub fn run(self, threads: usize) -> Vec<RunResult> {
        let BatchEngine { template, mut copies } = self;
        let per_thread = copies.len().div_ceil(threads.max(1)).max(1);
        let mut results: Vec<Option<RunResult>> = copies.iter().map(|_| None).collect();
        std::thread::scope(|scope| {
            for (engines, slots) in copies.chunks_mut(per_thread).zip(results.chunks_mut(per_thread)) {
                let template = &template;
                scope.spawn(move || {
                    for (engine, slot) in engines.iter_mut().zip(slots) {
                        *slot = Some(record::run(engine, template));
                    }
                });
            }
        });
        results.into_iter().map(|r| r.expect("every copy ran")).collect()
    }
}
