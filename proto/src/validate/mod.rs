//! Validation of a [`Job`]: every problem is reported with the path of the offending field.

use crate::job::*;
use crate::model::{Param, MAX_DELAY};
use crate::per_neuron::PerNeuron;
use std::collections::HashMap;
use std::fmt;

/// Configurable caps on the size of a job. A service sets these from its config.
#[derive(Debug, Clone, PartialEq)]
pub struct Limits {
    /// Most neurons in all populations together.
    pub max_neurons: u64,
    /// Synapses that are stored one by one: list entries plus one per one-to-one/ring-shift pair.
    /// All-to-all connectors cost no stored synapses.
    pub max_synapses: u64,
    /// Most steps a run may have (`run.steps`).
    pub max_steps: u32,
    /// Spikes listed explicitly in `times` generators.
    pub max_stimulus_spikes: u64,
    /// Recorded voltage samples: recorded neurons × steps.
    pub max_voltage_samples: u64,
}

/// Longest job or population name, in bytes: names are echoed in every status, event and result.
pub const MAX_NAME_BYTES: usize = 256;

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_neurons: 1 << 22,
            max_synapses: 1 << 25,
            max_steps: 10_000_000,
            max_stimulus_spikes: 1 << 25,
            max_voltage_samples: 1 << 27,
        }
    }
}

mod checker;
mod problems;
#[cfg(test)]
mod tests;

use checker::*;
pub use problems::*;

/// A job that passed [`validate`]. Engines, the mapper and the runners take this type, so they
/// may assume validity instead of checking again.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidJob(Job);

impl ValidJob {
    /// The job.
    pub fn job(&self) -> &Job {
        &self.0
    }

    /// The job, given back.
    pub fn into_job(self) -> Job {
        self.0
    }
}

impl std::ops::Deref for ValidJob {
    type Target = Job;

    fn deref(&self) -> &Job {
        &self.0
    }
}

/// Check a job against the format's rules and `limits`: the job as a [`ValidJob`], or every
/// problem found.
pub fn validate(job: &Job, limits: &Limits) -> Result<ValidJob, SpecErrors> {
    check(job, limits).map(|()| ValidJob(job.clone()))
}

/// [`validate`] for a job that is not needed afterwards: no copy is made.
pub fn validate_owned(job: Job, limits: &Limits) -> Result<ValidJob, SpecErrors> {
    check(&job, limits).map(|()| ValidJob(job))
}

fn check(job: &Job, limits: &Limits) -> Result<(), SpecErrors> {
    let format = (job.format != FORMAT_VERSION).then(|| SpecError {
        path: "format".into(),
        problem: Problem::UnsupportedFormat { got: job.format, expected: FORMAT_VERSION },
    });
    let name = (job.name.len() > MAX_NAME_BYTES)
        .then(|| SpecError { path: "name".into(), problem: Problem::NameTooLong { bytes: job.name.len() } });
    let mut errors = SpecErrors::default();
    format.into_iter().chain(name).for_each(|e| errors.push(e));
    if let Err(rest) = validate_parts(&job.network, &job.stimulus, &job.run, limits) {
        errors.more += rest.more;
        for error in rest.errors {
            errors.push(error);
        }
    }
    placement(job).for_each(|e| errors.push(e));
    if let Err(rest) = currents(job, limits) {
        errors.more += rest.more;
        rest.errors.into_iter().for_each(|e| errors.push(e));
    }
    if errors.errors.is_empty() {
        Ok(())
    } else {
        Err(errors)
    }
}

/// The job's placement: each entry a population of the job, once, with 1 to
/// [`MAX_NEURONS_PER_PE`] neurons per PE.
fn placement(job: &Job) -> impl Iterator<Item = SpecError> + '_ {
    let mut seen = std::collections::HashSet::new();
    job.placement.iter().enumerate().flat_map(move |(i, place)| {
        let path = format!("placement[{i}]");
        let name = &place.population;
        let mut found = Vec::new();
        if job.population_index(name).is_none() {
            let shown = name.chars().take(MAX_NAME_BYTES).collect();
            found.push(SpecError {
                path: format!("{path}.population"),
                problem: Problem::UnknownPopulation { name: shown },
            });
        } else if !seen.insert(name.as_str()) {
            found.push(SpecError {
                path: format!("{path}.population"),
                problem: Problem::DuplicatePlacement { name: name.clone() },
            });
        }
        if !(1..=MAX_NEURONS_PER_PE).contains(&place.max_neurons_per_pe) {
            let problem =
                Problem::NeuronsPerPeOutOfRange { value: place.max_neurons_per_pe, limit: MAX_NEURONS_PER_PE };
            found.push(SpecError { path: format!("{path}.max_neurons_per_pe"), problem });
        }
        found
    })
}

/// Check the parts of a job; used where one network is run with many stimuli (batch runs).
pub fn validate_parts(
    network: &Network,
    stimulus: &[SourceStimulus],
    run: &RunSettings,
    limits: &Limits,
) -> Result<(), SpecErrors> {
    Checker { network, stimulus, run, limits, errors: SpecErrors::default(), by_name: HashMap::new() }.check()
}

/// One part of a job checked against a network checked before: `check` runs on a checker whose
/// names resolve to the network's populations (a name used twice to its first, as the network's
/// own checks have it).
fn against_network<'a>(
    network: &'a Network,
    stimulus: &'a [SourceStimulus],
    run: &'a RunSettings,
    limits: &'a Limits,
    check: impl FnOnce(&mut Checker<'a>),
) -> Result<(), SpecErrors> {
    let by_name = network.populations.iter().enumerate().rev().map(|(i, p)| (p.name.as_str(), i)).collect();
    let mut checker = Checker { network, stimulus, run, limits, errors: SpecErrors::default(), by_name };
    check(&mut checker);
    if checker.errors.is_empty() {
        Ok(())
    } else {
        Err(checker.errors)
    }
}

/// The job's injected currents, against its network.
fn currents(job: &Job, limits: &Limits) -> Result<(), SpecErrors> {
    against_network(&job.network, &[], &job.run, limits, |checker| checker.currents(&job.currents))
}

/// Check stimulus for an already validated network (live inputs); paths start at `stimulus`.
pub fn validate_stimulus(network: &Network, stimulus: &[SourceStimulus], limits: &Limits) -> Result<(), SpecErrors> {
    let run = RunSettings { steps: 0, batch_steps: 1 };
    against_network(network, stimulus, &run, limits, Checker::stimulus)
}
