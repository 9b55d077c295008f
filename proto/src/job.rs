//! The job format: a network, the stimulus of its spike sources, and run settings.
//!
//! The same types serialise to JSON (files, HTTP) and postcard (zenoh, the board path). Every
//! optional field has a default, so hand-written JSON stays short. Weights and delays are read as
//! wide integers so that an out-of-range value is reported by [`crate::validate()`] with its path
//! instead of failing inside the parser.

use crate::per_neuron::PerNeuron;
use serde::{Deserialize, Serialize};

/// Version of the job format this crate reads and writes.
pub const FORMAT_VERSION: u32 = 1;

/// A complete, self-contained job.
///
/// In postcard, whose bytes do not name their fields, the `format` field holds the layout of the
/// bytes instead (`binary_layout`): jobs stored or sent before reset modes and `alif` existed
/// still decode, as jobs of the same meaning.
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct Job {
    /// Must equal [`FORMAT_VERSION`].
    pub format: u32,
    /// Free-form name, copied into the job's status and results; may be empty.
    #[cfg_attr(feature = "openapi", schema(required = false))]
    pub name: String,
    /// The populations and projections to simulate.
    pub network: Network,
    /// Generators of the `spike_source` populations; a source with no entry stays silent.
    #[cfg_attr(feature = "openapi", schema(required = false))]
    pub stimulus: Vec<SourceStimulus>,
    /// Number of steps and the batching of results.
    pub run: RunSettings,
    /// Where populations' neurons go on a board (placement only: the results are the same bits
    /// wherever a neuron runs); populations not listed are placed by the mapper alone.
    #[cfg_attr(feature = "openapi", schema(required = false))]
    pub placement: Vec<Placement>,
    /// Currents injected into neurons (PyNN's current sources), added to their `bias` step by
    /// step (MODEL.md §6b).
    #[cfg_attr(feature = "openapi", schema(required = false))]
    pub currents: Vec<CurrentInjection>,
}

/// At most `max_neurons_per_pe` neurons of `population` on one PE of a board (py-spinnaker2's
/// `set_max_atoms_per_core`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Placement {
    /// The population placed.
    pub population: String,
    /// Its most neurons on one PE, 1 to [`MAX_NEURONS_PER_PE`].
    pub max_neurons_per_pe: u32,
}

/// The most neurons a PE holds (the PE program's limit).
pub const MAX_NEURONS_PER_PE: u32 = 256;

mod binary_layout;

/// Populations and the projections between them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Network {
    /// The populations in network order; spike events and results refer to them by this index.
    pub populations: Vec<Population>,
    /// The synapses between populations, one connector each.
    #[serde(default)]
    pub projections: Vec<Projection>,
}

impl Network {
    /// Membrane voltage samples a run of `steps` records: recorded neurons × steps.
    pub fn voltage_samples(&self, steps: u32) -> u64 {
        let recorded: u64 = self
            .populations
            .iter()
            .map(|pop| match &pop.record.voltages {
                VoltageRecord::None => 0,
                VoltageRecord::All => pop.size as u64,
                VoltageRecord::Neurons(list) => list.len() as u64,
            })
            .sum();
        recorded * steps as u64
    }
}

/// A group of neurons with one model; parameters are shared or given per neuron.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Population {
    /// Unique, non-empty name that projections and stimuli refer to.
    pub name: String,
    /// Number of neurons, at least 1; neurons are indexed `0..size`.
    pub size: u32,
    /// The neuron model of every neuron of the population.
    pub model: Model,
    /// Neuron parameters; ignored for `spike_source`.
    #[serde(default)]
    pub params: Params,
    /// What to record: spikes, and which membrane voltages.
    #[serde(default)]
    pub record: Record,
}

/// Neuron models. See `proto/MODEL.md` for the arithmetic of each, and
/// [`crate::model::ModelDefinition`] for what each reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Model {
    /// S = S_exc − S_inh.
    Lif,
    /// S = S_exc · S_gain (the paper's multiplicative synapse).
    LifGain,
    /// S = S_exc · S_gain − S_inh (gated excitation with plain inhibition).
    LifGated,
    /// No state; fires when its stimulus says so.
    SpikeSource,
    /// `lif` with an adaptive threshold `theta + a`: `a` rises by `adapt_increment` at each
    /// spike and decays by `alpha_adapt` each step.
    Alif,
    /// Izhikevich's two-variable neuron (`a`, `b`, `c`, `d`), integrated as the chip does.
    Izhikevich,
    /// `lif` that, once at or above its threshold, spikes with probability `firing_prob` per
    /// step, by the counter-based draw of its population's `seed`.
    LifProb,
    /// py-spinnaker2's neuron for QUBO problems: `V ← β·V − 0.1·S − 0.15·V·(V² − 1) + noise`, the
    /// Gaussian noise (mean `0.1·theta`, spread `theta`) drawn from its population's `seed`.
    QuboNeuron,
    /// `lif` whose synapses are conductances: each trace, times its `g_unit`, pulls `V` toward
    /// its reversal potential, `S = G_exc·(e_exc − V) + G_inh·(e_inh − V)` (PyNN's `IF_cond_exp`).
    LifCond,
    /// `lif` with alpha-shaped synaptic currents: each channel's input enters a rise trace, from
    /// which its current rises and then decays (PyNN's `IF_curr_alpha`).
    LifAlpha,
}

impl Model {
    /// Every model, in the order of their codes.
    pub const ALL: [Model; 10] = [
        Model::Lif,
        Model::LifGain,
        Model::LifGated,
        Model::SpikeSource,
        Model::Alif,
        Model::Izhikevich,
        Model::LifProb,
        Model::QuboNeuron,
        Model::LifCond,
        Model::LifAlpha,
    ];
}

/// Synaptic channel of a neuron. Each has its own exponentially decaying trace.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Receptor {
    /// Excitatory channel: the trace `S_exc`, decaying with `alpha_exc`.
    Exc,
    /// Inhibitory channel: the trace `S_inh`, decaying with `alpha_inh` and subtracted from the drive.
    Inh,
    /// Gain channel: the trace `S_gain`, decaying with `alpha_gain` and multiplying `S_exc`.
    Gain,
}

impl Receptor {
    /// Every channel, in index order.
    pub const ALL: [Receptor; 3] = [Receptor::Exc, Receptor::Inh, Receptor::Gain];

    /// Index of this channel in per-channel arrays.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The channel's name as written in JSON: `exc`, `inh` or `gain`.
    pub fn name(self) -> &'static str {
        match self {
            Receptor::Exc => "exc",
            Receptor::Inh => "inh",
            Receptor::Gain => "gain",
        }
    }
}

/// Neuron parameters, each a scalar or a per-neuron array. A model reads only its own
/// ([`crate::model::ModelDefinition::params`]); the others must keep their defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default, deny_unknown_fields)]
pub struct Params {
    /// Firing threshold, > 0.
    pub theta: PerNeuron<f32>,
    /// Membrane decay, in [0, 1] (1: no leak).
    pub beta: PerNeuron<f32>,
    /// Constant bias added every non-refractory step.
    pub bias: PerNeuron<f32>,
    /// Steps the membrane is held after a spike.
    pub refractory: PerNeuron<u32>,
    /// Decay of the excitatory trace, in [0, 1] (0: a delta synapse).
    pub alpha_exc: PerNeuron<f32>,
    /// Decay of the inhibitory trace, in [0, 1] (0: a delta synapse).
    pub alpha_inh: PerNeuron<f32>,
    /// Decay of the gain trace, in [0, 1].
    pub alpha_gain: PerNeuron<f32>,
    /// Membrane value after a spike, where `reset` is `v_reset`.
    pub v_reset: PerNeuron<f32>,
    /// Membrane value before step 0.
    pub v_init: PerNeuron<f32>,
    /// What a spike does to the membrane, for the whole population.
    pub reset: Reset,
    /// `alif`: decay of the threshold adaptation per step, in [0, 1].
    pub alpha_adapt: PerNeuron<f32>,
    /// `alif`: rise of the threshold adaptation at each spike.
    pub adapt_increment: PerNeuron<f32>,
    /// `izhikevich`: time scale of the recovery variable `u` (default 0.02).
    pub a: PerNeuron<f32>,
    /// `izhikevich`: sensitivity of `u` to `v` (default 0.2).
    pub b: PerNeuron<f32>,
    /// `izhikevich`: `v` after a spike (default −65).
    pub c: PerNeuron<f32>,
    /// `izhikevich`: rise of `u` at a spike (default 2).
    pub d: PerNeuron<f32>,
    /// `lif_prob`: probability of a spike per step at or above the threshold, in [0, 1]
    /// (default 1).
    pub firing_prob: PerNeuron<f32>,
    /// `lif_prob`, `qubo_neuron`: seed of the population's draws.
    pub seed: u64,
    /// `lif_cond`: reversal potential of the excitatory channel (default 4).
    pub e_exc: PerNeuron<f32>,
    /// `lif_cond`: reversal potential of the inhibitory channel (default −1).
    pub e_inh: PerNeuron<f32>,
    /// `lif_cond`: conductance of one unit of the excitatory trace, as the fraction of the way
    /// to `e_exc` it takes the membrane in a step (default 0.01).
    pub g_unit_exc: PerNeuron<f32>,
    /// `lif_cond`: conductance of one unit of the inhibitory trace (default 0.01).
    pub g_unit_inh: PerNeuron<f32>,
    /// `lif_alpha`: the weight of the excitatory rise in the drive (default 0).
    pub rise_exc: PerNeuron<f32>,
    /// `lif_alpha`: the weight of the inhibitory rise in the drive (default 0).
    pub rise_inh: PerNeuron<f32>,
}

/// What a spike does to the membrane (MODEL.md §4, step 6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Reset {
    /// `V ← v_reset` (the default).
    #[default]
    VReset,
    /// `V ← V − θ`, θ the threshold in force that step: the charge above it is kept.
    Subtract,
    /// `V ← +0`.
    Zero,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            theta: 1.0.into(),
            beta: 0.0.into(),
            bias: 0.0.into(),
            refractory: 0.into(),
            alpha_exc: 0.0.into(),
            alpha_inh: 0.0.into(),
            alpha_gain: 0.0.into(),
            v_reset: 0.0.into(),
            v_init: 0.0.into(),
            reset: Reset::VReset,
            alpha_adapt: 0.0.into(),
            adapt_increment: 0.0.into(),
            a: 0.02.into(),
            b: 0.2.into(),
            c: (-65.0).into(),
            d: 2.0.into(),
            firing_prob: 1.0.into(),
            seed: 0,
            e_exc: 4.0.into(),
            e_inh: (-1.0).into(),
            g_unit_exc: 0.01.into(),
            g_unit_inh: 0.01.into(),
            rise_exc: 0.0.into(),
            rise_inh: 0.0.into(),
        }
    }
}

impl Params {
    /// The trace decay of one channel.
    pub fn alpha(&self, receptor: Receptor) -> &PerNeuron<f32> {
        match receptor {
            Receptor::Exc => &self.alpha_exc,
            Receptor::Inh => &self.alpha_inh,
            Receptor::Gain => &self.alpha_gain,
        }
    }

    /// Neuron `i`'s membrane value after a spike where the reset is to a value (`v_reset`, or
    /// +0 for `zero`; unused for `subtract`).
    pub fn reset_value(&self, i: usize) -> f32 {
        match self.reset {
            Reset::Zero => 0.0,
            Reset::VReset | Reset::Subtract => self.v_reset.get(i),
        }
    }
}

/// What to record of a population.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(default, deny_unknown_fields)]
pub struct Record {
    /// Whether the population's spikes are recorded (default true).
    pub spikes: bool,
    /// Which neurons' membrane voltages are recorded (default none; a `spike_source` has none).
    pub voltages: VoltageRecord,
}

impl Default for Record {
    fn default() -> Self {
        Record { spikes: true, voltages: VoltageRecord::None }
    }
}

/// Which membrane voltages to record: `"none"`, `"all"` or `{"neurons": [0, 3]}`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum VoltageRecord {
    /// No voltages (the default).
    #[default]
    None,
    /// Every neuron of the population, in index order.
    All,
    /// The listed neuron indices, in this order.
    Neurons(Vec<u32>),
}

impl VoltageRecord {
    /// The recorded neuron indices of a population of `size`, in recording order.
    pub fn indices(&self, size: u32) -> Vec<u32> {
        match self {
            VoltageRecord::None => Vec::new(),
            VoltageRecord::All => (0..size).collect(),
            VoltageRecord::Neurons(list) => list.clone(),
        }
    }
}

/// A directed, homogeneous set of synapses from one population onto a channel of another.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Projection {
    /// Name of the population whose spikes the synapses carry.
    pub pre: String,
    /// Name of the receiving population; it may not be a `spike_source`.
    pub post: String,
    /// Channel of the post neurons that the synapses feed; the post model must have it.
    pub receptor: Receptor,
    /// Which pre neurons reach which post neurons, with what weight and delay.
    pub connector: Connector,
    /// The weights' format on the chip: `int8` (the default) or `int21`.
    #[serde(default)]
    pub weights: WeightFormat,
}

/// How a projection's weights are stored on the chip (MODEL.md §1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum WeightFormat {
    /// Signed 8-bit, −128..=127: 3 bytes per listed synapse.
    #[default]
    Int8,
    /// Signed 21-bit, −1048576..=1048575 (the chip's `_32bit` synapses): 4 bytes per listed synapse.
    Int21,
}

impl WeightFormat {
    /// The format's name as written in JSON.
    pub fn name(self) -> &'static str {
        match self {
            WeightFormat::Int8 => "int8",
            WeightFormat::Int21 => "int21",
        }
    }

    /// The largest magnitude a weight of the format has (that of its most negative value).
    pub fn magnitude(self) -> u64 {
        match self {
            WeightFormat::Int8 => 1 << 7,
            WeightFormat::Int21 => 1 << 20,
        }
    }

    /// Whether `weight` fits the format.
    pub fn holds(self, weight: i64) -> bool {
        let m = self.magnitude() as i64;
        (-m..m).contains(&weight)
    }
}

/// How pre neurons connect to post neurons. Structured connectors stay structured in every engine.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Connector {
    /// Pre i → post i; both populations have the same size.
    OneToOne(Weighted),
    /// Every pre → every post; with `allow_self: false`, pre i does not reach post i.
    AllToAll(AllToAll),
    /// Pre i → post (i + offset) mod n; both populations have the same size n.
    RingShift(RingShift),
    /// An explicit synapse list.
    List(Vec<Synapse>),
}

impl Connector {
    /// Calls `synapse(pre, post, weight, delay)` for every synapse of this connector from a
    /// population of `n_pre` neurons to one of `n_post` (MODEL.md §5, "Connectors"), in the
    /// connector's order: the one expansion of a connector, for the engines that expand it.
    pub fn for_each_synapse(&self, n_pre: u32, n_post: u32, mut synapse: impl FnMut(u32, u32, i64, u32)) {
        match self {
            Connector::OneToOne(w) => (0..n_pre).for_each(|i| synapse(i, i, w.weight, w.delay)),
            Connector::RingShift(r) => {
                // Reduced first: `i + offset` overflows for offsets near the ends of i64.
                let shift = r.offset.rem_euclid(n_post as i64) as u64;
                (0..n_pre).for_each(|i| synapse(i, ((i as u64 + shift) % n_post as u64) as u32, r.weight, r.delay));
            }
            Connector::AllToAll(a) => {
                for i in 0..n_pre {
                    (0..n_post).filter(|&j| a.allow_self || i != j).for_each(|j| synapse(i, j, a.weight, a.delay));
                }
            }
            Connector::List(list) => list.iter().for_each(|s| synapse(s.pre, s.post, s.weight, s.delay)),
        }
    }
}

/// Weight and delay shared by all synapses of a structured connector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Weighted {
    /// Signed 8-bit on the chip; read wide so that the range check can name the field.
    pub weight: i64,
    /// Arrives `delay + 1` steps after the spike; 0..=7.
    #[serde(default)]
    pub delay: u32,
}

/// Every pre neuron to every post neuron, all synapses with one weight and delay.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct AllToAll {
    /// Weight of every synapse, -128..=127 (signed 8-bit on the chip).
    pub weight: i64,
    /// Arrives `delay + 1` steps after the spike; 0..=7.
    #[serde(default)]
    pub delay: u32,
    /// Whether pre neuron i also reaches post neuron i (by index, even between two populations); default false.
    #[serde(default)]
    pub allow_self: bool,
}

/// Pre neuron i to post neuron `(i + offset) mod n`, all synapses with one weight and delay.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct RingShift {
    /// Index shift from pre to post neuron; negative offsets wrap (mathematical modulo).
    pub offset: i64,
    /// Weight of every synapse, -128..=127 (signed 8-bit on the chip).
    pub weight: i64,
    /// Arrives `delay + 1` steps after the spike; 0..=7.
    #[serde(default)]
    pub delay: u32,
}

/// One synapse of an explicit list.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Synapse {
    /// Index of the neuron in the projection's pre population.
    pub pre: u32,
    /// Index of the neuron in the projection's post population.
    pub post: u32,
    /// Weight, -128..=127; duplicate synapses are separate and add up.
    pub weight: i64,
    /// Arrives `delay + 1` steps after the spike; 0..=7.
    #[serde(default)]
    pub delay: u32,
}

/// The stimulus of one `spike_source` population: the union of its generators.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SourceStimulus {
    /// Name of the `spike_source` population that the generators drive.
    pub population: String,
    /// The generators; several firing at one step still make one spike.
    pub generators: Vec<Generator>,
}

/// A spike generator. A source neuron fires at a step if any of its generators fires there.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum Generator {
    /// Explicit spike steps per neuron.
    Times(Vec<NeuronTimes>),
    /// Regular firing over a step range with a per-neuron ISI and phase.
    Periodic(Periodic),
    /// Consecutive segments, each with its own per-neuron ISI and phase.
    Schedule(Vec<Segment>),
    /// Independent per-step firing with a per-neuron probability, from the counter-based PRNG.
    Poisson(Poisson),
    /// Poisson firing with a dead time after each of its spikes: `p / (1 + p·refractory)`
    /// spikes per step.
    PoissonRefractory(PoissonRefractory),
}

/// The listed spike steps of one source neuron.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct NeuronTimes {
    /// Index of the neuron in the source population.
    pub neuron: u32,
    /// Steps at which it fires; duplicates make one spike, and steps at or past the end of the run never happen.
    pub steps: Vec<u32>,
}

/// Fires at `start + phase + k·isi` for k = 0, 1, … while the step is below `stop`.
/// An ISI of 0 silences that neuron.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Periodic {
    /// Inter-spike interval in steps, per neuron; 0 silences the neuron.
    pub isi: PerNeuron<u32>,
    /// Steps from `start` to each neuron's first spike (default 0).
    #[serde(default = "zero_phase")]
    pub phase: PerNeuron<u32>,
    /// First step of the range (default 0).
    #[serde(default)]
    pub start: u32,
    /// Exclusive end; absent means the end of the run.
    #[serde(default)]
    pub stop: Option<u32>,
}

/// Periodic firing over the step range `[from, to)`; the schedule's segments must not overlap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Segment {
    /// First step of the segment.
    pub from: u32,
    /// Exclusive end step; must be greater than `from`.
    pub to: u32,
    /// Inter-spike interval in steps, per neuron; 0 silences the neuron.
    pub isi: PerNeuron<u32>,
    /// Steps from `from` to each neuron's first spike (default 0).
    #[serde(default = "zero_phase")]
    pub phase: PerNeuron<u32>,
}

/// Independent firing at each step of `[start, stop)` with probability `p`, by the counter-based
/// draw of MODEL.md.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct Poisson {
    /// Probability of a spike per step, in [0, 1].
    pub p: PerNeuron<f64>,
    /// Seed of the draw; with the neuron index and the step it fixes every spike, on every engine.
    pub seed: u64,
    /// First step of the range (default 0).
    #[serde(default)]
    pub start: u32,
    /// Exclusive end; absent means the end of the run.
    #[serde(default)]
    pub stop: Option<u32>,
}

/// [`Poisson`] firing that, after each spike it makes, is silent for `refractory` steps
/// (MODEL.md §6): a neuron fires at a step if its draw says so and this generator has not made
/// it fire in the `refractory` steps before.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct PoissonRefractory {
    /// Probability of a spike per step outside the dead time, in [0, 1].
    pub p: PerNeuron<f64>,
    /// Seed of the draw, as [`Poisson::seed`].
    pub seed: u64,
    /// Steps of silence after each spike, per neuron.
    pub refractory: PerNeuron<u32>,
    /// First step of the range (default 0).
    #[serde(default)]
    pub start: u32,
    /// Exclusive end; absent means the end of the run.
    #[serde(default)]
    pub stop: Option<u32>,
}

impl PoissonRefractory {
    /// The generator without its dead time: what the draws and the range are.
    pub fn draws(&self) -> Poisson {
        Poisson { p: self.p.clone(), seed: self.seed, start: self.start, stop: self.stop }
    }
}

/// A current injected into some neurons of one population (MODEL.md §6b): from step to step its
/// value is added to each one's `bias`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct CurrentInjection {
    /// The population, of a model that reads `bias`.
    pub population: String,
    /// The neurons it reaches, by index in the population, each once; absent: every neuron.
    #[serde(default)]
    pub neurons: Option<Vec<u32>>,
    /// Its value at each step.
    pub source: CurrentSource,
}

impl CurrentInjection {
    /// The neurons it reaches of its population of `size`: those listed, else every one.
    pub fn reached(&self, size: u32) -> Vec<u32> {
        self.neurons.clone().unwrap_or_else(|| (0..size).collect())
    }
}

/// The value of an injected current at each step, in the membrane's units per step (as `bias`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(rename_all = "snake_case")]
pub enum CurrentSource {
    /// Piecewise constant: from each change's step on, its amplitude; 0 before the first. The
    /// steps strictly increase (PyNN's `DCSource` is two changes, `StepCurrentSource` its list).
    Steps(Vec<CurrentChange>),
    /// `offset + amplitude·sin(2π·turns)` over `[start, stop)`, the turns counted in 2⁻³² of a
    /// turn (PyNN's `ACSource`).
    Sine(SineCurrent),
    /// `mean + stdev·normal(seed, i, k)` over `[start, stop)`, a new draw every `interval`
    /// steps (PyNN's `NoisyCurrentSource`).
    Noise(NoiseCurrent),
}

/// From step `step` on, the current is `amplitude`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct CurrentChange {
    /// The first step of the amplitude.
    pub step: u32,
    /// The current from then on.
    pub amplitude: f32,
}

/// A sinusoidal current; at step `t` of `[start, stop)` its phase is
/// `phase + frequency·(t − start)` turns in units of 2⁻³² (wrapping), exact integers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct SineCurrent {
    /// The sine's amplitude.
    pub amplitude: f32,
    /// Added to the sine while the source is on (default 0).
    #[serde(default)]
    pub offset: f32,
    /// Turns per step, in units of 2⁻³² of a turn.
    pub frequency: u32,
    /// The phase at `start`, in units of 2⁻³² of a turn (default 0).
    #[serde(default)]
    pub phase: u32,
    /// First step of the range (default 0).
    #[serde(default)]
    pub start: u32,
    /// Exclusive end; absent means the end of the run.
    #[serde(default)]
    pub stop: Option<u32>,
}

/// A noisy current: a new value every `interval` steps from `start`, drawn per neuron.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct NoiseCurrent {
    /// The current's mean.
    pub mean: f32,
    /// Its standard deviation.
    pub stdev: f32,
    /// Seed of the draws; with the neuron's index and the draw's number it fixes each value.
    pub seed: u64,
    /// Steps each drawn value holds, at least 1 (default 1).
    #[serde(default = "one_step")]
    pub interval: u32,
    /// First step of the range (default 0).
    #[serde(default)]
    pub start: u32,
    /// Exclusive end; absent means the end of the run.
    #[serde(default)]
    pub stop: Option<u32>,
}

fn one_step() -> u32 {
    1
}

fn zero_phase() -> PerNeuron<u32> {
    PerNeuron::Scalar(0)
}

/// How long to run and how to cut results into batches.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct RunSettings {
    /// Number of steps to run, numbered `0..steps`.
    pub steps: u32,
    /// Steps per spike batch in streamed results.
    #[serde(default = "default_batch_steps")]
    pub batch_steps: u32,
}

fn default_batch_steps() -> u32 {
    100
}

impl Job {
    /// Index of the population called `name`.
    pub fn population_index(&self, name: &str) -> Option<usize> {
        self.network.populations.iter().position(|p| p.name == name)
    }

    /// Membrane voltage samples the job records: recorded neurons × steps.
    pub fn voltage_samples(&self) -> u64 {
        self.network.voltage_samples(self.run.steps)
    }
}
