//! What validation finds: each problem with the path of its field, kept up to a bound.

use super::*;

/// One problem of a job spec, located by the path of the field, e.g.
/// `network.projections[2].connector.list[17].weight`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{path}: {problem}")]
pub struct SpecError {
    /// Path of the offending field in the job, e.g. `network.populations[2].size`.
    pub path: String,
    /// What is wrong with that field.
    pub problem: Problem,
}

/// What is wrong with one field of a job.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Problem {
    /// The job's `format` is not the version this build reads.
    #[error("format {got} is not supported (this build reads format {expected})")]
    UnsupportedFormat {
        /// The `format` the job declares.
        got: u32,
        /// The format this build reads, `FORMAT_VERSION`.
        expected: u32,
    },
    /// A weight does not fit its projection's format (`int8` by default).
    #[error("{value} is outside {format} ({min}..={max})")]
    WeightOutOfFormat {
        /// The weight given.
        value: i64,
        /// The projection's format, e.g. `int8`.
        format: &'static str,
        /// Its smallest weight.
        min: i64,
        /// Its largest weight.
        max: i64,
    },
    /// A delay is longer than the delay ring allows.
    #[error("delay {value} is larger than {max} (the chip has 8 delay slots)")]
    DelayTooLarge {
        /// The delay given, in steps.
        value: u32,
        /// The largest delay, `MAX_DELAY` (7 steps).
        max: u32,
    },
    /// A population name matches no population of the network.
    #[error("no population is called {name:?}")]
    UnknownPopulation {
        /// The name given.
        name: String,
    },
    /// Two populations have the same name.
    #[error("population name {name:?} is used twice")]
    DuplicatePopulation {
        /// The repeated name.
        name: String,
    },
    /// A population's `name` is empty.
    #[error("population name must not be empty")]
    EmptyName,
    /// A population is placed twice.
    #[error("population {name:?} is placed twice")]
    DuplicatePlacement {
        /// The population placed twice.
        name: String,
    },
    /// A placement's `max_neurons_per_pe` is not 1 to the PE's limit.
    #[error("{value} neurons per PE: a PE holds 1 to {limit}")]
    NeuronsPerPeOutOfRange {
        /// The number given.
        value: u32,
        /// The PE's limit.
        limit: u32,
    },
    /// A job's or population's name is longer than [`MAX_NAME_BYTES`].
    #[error("the name is {bytes} bytes long; at most {MAX_NAME_BYTES}")]
    NameTooLong {
        /// The name's length in bytes.
        bytes: usize,
    },
    /// A population's `size` is 0.
    #[error("population size must be at least 1")]
    EmptyPopulation,
    /// A count that must be at least 1 is 0 (`run.batch_steps`).
    #[error("must be at least 1")]
    Zero,
    /// A neuron index is not below the size of its population.
    #[error("index {index} is out of range for population {population:?} of size {size}")]
    IndexOutOfRange {
        /// The index given.
        index: u64,
        /// Name of the population it indexes.
        population: String,
        /// Number of neurons of that population.
        size: u32,
    },
    /// A threshold `theta` is not greater than 0.
    #[error("theta must be > 0, got {value}")]
    ThetaNotPositive {
        /// The threshold given.
        value: f32,
    },
    /// A decay (`beta` or an `alpha_*`) is outside [0, 1].
    #[error("decay must be in [0, 1], got {value}")]
    DecayOutOfRange {
        /// The decay given.
        value: f32,
    },
    /// A neuron parameter is NaN or infinite.
    #[error("must be finite, got {value}")]
    NotFinite {
        /// The value given, widened to f64.
        value: f64,
    },
    /// A Poisson probability `p` is outside [0, 1] (or NaN).
    #[error("probability must be in [0, 1], got {value}")]
    ProbabilityOutOfRange {
        /// The probability given.
        value: f64,
    },
    /// A per-neuron array does not have one entry per neuron.
    #[error("array has {got} entries but the population has {expected} neurons")]
    LengthMismatch {
        /// Number of neurons of the population.
        expected: u32,
        /// Number of entries of the array.
        got: usize,
    },
    /// A `one_to_one` or `ring_shift` connector joins populations of different sizes.
    #[error("{connector} needs equal sizes, but pre has {pre} neurons and post has {post}")]
    SizeMismatch {
        /// The connector, `one_to_one` or `ring_shift`.
        connector: &'static str,
        /// Number of neurons of the pre population.
        pre: u32,
        /// Number of neurons of the post population.
        post: u32,
    },
    /// A parameter the population's model does not read is given (only a channel's decay may
    /// be, for the channels a model lacks: it is never read).
    #[error("model {model} has no parameter {param}")]
    ParamNotOnModel {
        /// The parameter given, e.g. `adapt_increment`.
        param: &'static str,
        /// The population's model, e.g. `lif`.
        model: &'static str,
    },
    /// A projection targets a channel that the post population's model lacks.
    #[error("model {model} has no {receptor} channel (it has: {available})")]
    ReceptorNotOnModel {
        /// The channel targeted, e.g. `inh`.
        receptor: &'static str,
        /// The post population's model, e.g. `lif_gain`.
        model: &'static str,
        /// The model's channels, comma-separated.
        available: String,
    },
    /// A projection's post population is a `spike_source`, which has no synapses.
    #[error("a spike_source has no synapses; use it as pre only")]
    ProjectionOntoSource,
    /// A stimulus or live input names a population that is not a `spike_source`.
    #[error("population {name:?} is a {model}, not a spike_source")]
    NotASpikeSource {
        /// Name of the population.
        name: String,
        /// Its model, e.g. `lif`.
        model: &'static str,
    },
    /// Voltages are to be recorded of a `spike_source`, which has no membrane.
    #[error("a spike_source has no membrane voltage to record")]
    VoltageOfSource,
    /// A step range ends before it starts: a segment's `to` not after its `from`, or a `stop` before its `start`.
    #[error("range is empty or reversed: from {from} to {to}")]
    BadRange {
        /// First step of the range.
        from: u32,
        /// Exclusive end step of the range.
        to: u32,
    },
    /// A schedule segment starts before an earlier segment ends.
    #[error("segment starts at {from}, before the previous segment ends at {previous_end}")]
    OverlappingSegments {
        /// First step of the segment.
        from: u32,
        /// Latest exclusive end step of the segments before it.
        previous_end: u32,
    },
    /// A live generator update brings generators that would fire before the update's step.
    #[error(
        "a live update at step {step} may not bring spikes from step {first}: its generators start at or after it"
    )]
    BeforeUpdate {
        /// The earliest step at which the generator may fire.
        first: u32,
        /// The step of the update.
        step: u32,
    },
    /// A current is injected into a population whose model has no input current (`bias`).
    #[error("population {name:?} is a {model}, which takes no injected current (it has no bias)")]
    NoCurrentInput {
        /// Name of the population.
        name: String,
        /// Its model, e.g. `qubo_neuron`.
        model: &'static str,
    },
    /// A neuron is listed twice in one list that names each once.
    #[error("neuron {index} is listed twice")]
    DuplicateNeuron {
        /// The neuron's index.
        index: u32,
    },
    /// A step of a list that must strictly increase does not.
    #[error("step {step} does not come after the step before it, {previous}")]
    StepsNotIncreasing {
        /// The step given.
        step: u32,
        /// The step before it in the list.
        previous: u32,
    },
    /// A size of the job is over one of the service's `Limits`.
    #[error("{what} is {value}, over the limit of {limit}")]
    LimitExceeded {
        /// What is counted, e.g. `total neurons`.
        what: &'static str,
        /// The job's count.
        value: u64,
        /// The limit.
        limit: u64,
    },
    /// The inputs that could reach one neuron's channel in a step could sum past the exact i32
    /// sum: each input counts the largest magnitude of its projection's weight format.
    #[error("the inputs that can reach one neuron's channel in a step sum to up to {value} in magnitude; the exact integer sum allows at most {limit}")]
    FanInTooLarge {
        /// Worst-case Σ inputs × largest weight magnitude per step to one channel of one post
        /// neuron, over the projections so far.
        value: u64,
        /// The largest allowed, `i32::MAX`.
        limit: u64,
    },
}

/// Problems of a job kept one by one; past this many only their number is kept, so that a
/// refusal stays small however bad the job.
pub const MAX_PROBLEMS: usize = 100;

/// The problems found in a job, in document order: the first [`MAX_PROBLEMS`] of them, and the
/// number of the rest.
#[derive(Debug, Clone, Default, PartialEq, thiserror::Error)]
pub struct SpecErrors {
    /// The first problems, in document order.
    pub errors: Vec<SpecError>,
    /// How many more problems were found.
    pub more: u64,
}

impl SpecErrors {
    /// One problem of `error` alone.
    pub fn one(error: SpecError) -> SpecErrors {
        SpecErrors { errors: vec![error], more: 0 }
    }

    /// Add a problem (or count it, once [`MAX_PROBLEMS`] are kept).
    pub fn push(&mut self, error: SpecError) {
        if self.errors.len() < MAX_PROBLEMS {
            self.errors.push(error);
        } else {
            self.more += 1;
        }
    }

    /// Whether no problem was found.
    pub fn is_empty(&self) -> bool {
        self.errors.is_empty()
    }

    /// All problems found, kept or counted.
    pub fn count(&self) -> u64 {
        self.errors.len() as u64 + self.more
    }
}

impl fmt::Display for SpecErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, e) in self.errors.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{e}")?;
        }
        if self.more > 0 {
            write!(f, "\n… and {} more problem(s)", self.more)?;
        }
        Ok(())
    }
}
