//! The memory image of one PE: what the loader writes into the PE's SRAM and what the emulator
//! (like the chip's runtime) interprets. `LAYOUT.md` documents every byte; this file is the one
//! place that computes the layout, so the mapper's memory estimate is the loader's byte count.

use crate::chip::SRAM_BYTES_PER_PE;
use s2_proto::Model;

/// Magic number at header byte 0 that marks a PE image: "S2PE" read as a little-endian u32.
pub const IMAGE_MAGIC: u32 = 0x4550_3253; // "S2PE" little-endian
/// Image format version at header byte 4; `decode` rejects any other.
pub const IMAGE_VERSION: u16 = 9;

/// The regions of an image, in SRAM order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Region {
    /// Magic, version, PE, kind, model, neuron count and the region table (`HEADER_BYTES` bytes at offset 0).
    Header,
    /// The number of ticks to run (one u32).
    Timer,
    /// This PE's routing key and the 152-bit map of the PEs that receive its spikes.
    Routing,
    /// Neuron parameter records, of the model's size ([`record_bytes`]), or one record for all
    /// (neuron PEs only).
    Params,
    /// Entries of 28 bytes that match incoming spike keys to rows of synapses (neuron PEs only).
    PopulationTable,
    /// Explicit per-source-neuron synapse lists, into which `list` population-table entries point.
    SynapseRows,
    /// Source programs (stored, periodic, Poisson) of a spike-source PE; the injected currents
    /// of a neuron PE.
    Stimulus,
    /// Whether spikes are recorded, which neurons' voltages, and the DRAM addresses they go to.
    Recording,
    /// The PE program's state (tick, spike counts, membranes, traces, counters, delay rings):
    /// reserved, not written by the loader.
    State,
}

impl Region {
    /// Every region, in SRAM order (the order of the header's region table).
    pub const ALL: [Region; 9] = [
        Region::Header,
        Region::Timer,
        Region::Routing,
        Region::Params,
        Region::PopulationTable,
        Region::SynapseRows,
        Region::Stimulus,
        Region::Recording,
        Region::State,
    ];
    /// The region's name as error messages write it.
    pub fn name(self) -> &'static str {
        match self {
            Region::Header => "header",
            Region::Timer => "timer",
            Region::Routing => "routing table",
            Region::Params => "neuron parameters",
            Region::PopulationTable => "population table",
            Region::SynapseRows => "synapse rows",
            Region::Stimulus => "stimulus",
            Region::Recording => "recording",
            Region::State => "state",
        }
    }
}

/// Bytes of the header: magic, version, PE, kind, model, neurons, and (offset, length) per region.
pub const HEADER_BYTES: usize = 4 + 2 + 2 + 1 + 1 + 2 + 8 * 9;
/// The PE program's state of the whole PE: next tick, silence tick, spike count (8 bytes), this
/// tick's spike bits and the injected ones (32 bytes each), the all-to-all rings (3 × 8 i32),
/// the last packet's source key and its first table entry. `firmware/s2pe.h`'s
/// `S2PE_STATE_BYTES_PER_PE`.
pub const STATE_BYTES_PER_PE: usize = 4 + 4 + 8 + 32 + 32 + 96 + 8;
/// The PE program's state per neuron of a neuron PE: V, three traces, refractory counter, the
/// model's second variable (`alif`'s adaptation; 4 bytes each), three 8-slot integer rings (96
/// bytes).
pub const STATE_BYTES_PER_NEURON: usize = 4 + 12 + 4 + 4 + 96;
/// The PE program's state per current of a neuron PE with injected currents (a step list's
/// cursor), after a copy of its parameter records, one per neuron ([`record_bytes`]), whose
/// biases are those in force at the tick.
pub const STATE_BYTES_PER_CURRENT: usize = 4;
/// The PE program's state per program of a source PE: the cursor of a stored program; and per
/// neuron of a periodic program, the next tick it fires, and of a refractory Poisson program,
/// the tick from which it may fire again.
pub const STATE_BYTES_PER_PROGRAM: usize = 4;

/// Parameters of one neuron, in image order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeuronRecord {
    /// Firing threshold: the neuron spikes when its membrane reaches it (MODEL.md `theta`).
    pub theta: f32,
    /// Membrane decay factor per tick, in [0, 1].
    pub beta: f32,
    /// Constant input added to the membrane each tick (MODEL.md `B`).
    pub bias: f32,
    /// Membrane value after a spike where the reset does not subtract (+0 for `reset: zero`).
    pub v_reset: f32,
    /// Membrane value before tick 0.
    pub v_init: f32,
    /// Ticks the membrane is held after a spike.
    pub refractory: u32,
    /// Trace decay factors per tick of the exc, inh and gain channels, in that order, each in [0, 1].
    pub alpha: [f32; 3],
    /// Whether a spike subtracts the threshold in force (`reset: subtract`).
    pub subtract: bool,
    /// `alif`: the adaptation's decay and increment (written only for `alif`).
    pub adaptation: [f32; 2],
    /// `izhikevich`: a, b, c, d (written only for `izhikevich`).
    pub izhikevich: [f32; 4],
    /// `lif_prob`, `qubo_neuron`: its population's seed, the population index of the PE's
    /// neuron 0, and the neuron's draw threshold (the seed and index written only for these two,
    /// the threshold only for `lif_prob`).
    pub chance: (u64, u32, u64),
    /// `lif_cond`: e_exc, e_inh, g_unit_exc, g_unit_inh (written only for `lif_cond`).
    pub conductance: [f32; 4],
    /// `lif_alpha`: rise_exc, rise_inh (written only for `lif_alpha`).
    pub rise: [f32; 2],
}

impl NeuronRecord {
    /// Neuron `i`'s record of parameters `p`, on a PE whose neuron 0 is the population's `first`.
    pub fn of(p: &s2_proto::Params, i: usize, first: u32) -> NeuronRecord {
        NeuronRecord {
            theta: p.theta.get(i),
            beta: p.beta.get(i),
            bias: p.bias.get(i),
            v_reset: p.reset_value(i),
            v_init: p.v_init.get(i),
            refractory: p.refractory.get(i),
            alpha: s2_proto::Receptor::ALL.map(|r| p.alpha(r).get(i)),
            subtract: p.reset == s2_proto::Reset::Subtract,
            adaptation: [p.alpha_adapt.get(i), p.adapt_increment.get(i)],
            izhikevich: [p.a.get(i), p.b.get(i), p.c.get(i), p.d.get(i)],
            chance: (p.seed, first, s2_proto::model::firing_threshold(p.firing_prob.get(i))),
            conductance: [p.e_exc.get(i), p.e_inh.get(i), p.g_unit_exc.get(i), p.g_unit_inh.get(i)],
            rise: [p.rise_exc.get(i), p.rise_inh.get(i)],
        }
    }

    /// The record's values as bits, for comparing records exactly.
    pub fn bits(&self) -> [u32; 27] {
        let [a, b, c] = self.alpha.map(f32::to_bits);
        let [ia, ib, ic, id] = self.izhikevich.map(f32::to_bits);
        let [ee, ei, ge, gi] = self.conductance.map(f32::to_bits);
        [
            self.theta.to_bits(),
            self.beta.to_bits(),
            self.bias.to_bits(),
            self.v_reset.to_bits(),
            self.v_init.to_bits(),
            self.refractory,
            a,
            b,
            c,
            self.subtract as u32,
            self.adaptation[0].to_bits(),
            self.adaptation[1].to_bits(),
            ia,
            ib,
            ic,
            id,
            self.chance.0 as u32,
            (self.chance.0 >> 32) as u32,
            self.chance.1,
            self.chance.2 as u32,
            (self.chance.2 >> 32) as u32,
            ee,
            ei,
            ge,
            gi,
            self.rise[0].to_bits(),
            self.rise[1].to_bits(),
        ]
    }
}

/// Bytes of one parameter record of a `model` neuron (LAYOUT.md, "Neuron parameters"): the
/// membrane's 40, and what the model adds. Each model's entry of the PE program's model table
/// says the same.
pub fn record_bytes(model: Model) -> usize {
    match model {
        Model::Lif | Model::LifGain | Model::LifGated => 40,
        Model::Alif | Model::LifAlpha => 48,
        Model::Izhikevich | Model::LifCond => 56,
        Model::LifProb => 60,
        Model::QuboNeuron => 52,
        Model::SpikeSource => 0,
    }
}

/// How the synapses of one source slice reach this PE's neurons.
#[derive(Debug, Clone, PartialEq)]
pub enum Row {
    /// Source neuron j → local neuron j + offset, when that is in range.
    OneToOne {
        /// Source slice start minus this PE's slice start, in population indices.
        offset: i32,
    },
    /// Source neuron j (global `src_start + j`) → global `(src_start + j + shift) mod pop_size`,
    /// local = global − post_start when in range.
    RingShift {
        /// Population index of the source slice's first neuron.
        src_start: u32,
        /// Population index of this PE's first neuron.
        post_start: u32,
        /// Size of the population, the modulus of the shift.
        pop_size: u32,
        /// Shift added to the source index, already reduced to 0..pop_size.
        shift: u32,
    },
    /// Every local neuron (a population-wide counter), minus neuron j + self_offset when
    /// `allow_self` is false.
    AllToAll {
        /// Source slice start minus this PE's slice start: source neuron j is local neuron j + self_offset.
        self_offset: i32,
        /// Whether a neuron also reaches the neuron of the same index (the connector's `allow_self`).
        allow_self: bool,
    },
    /// Explicit synapses per source neuron: (local target, weight, delay), the weights of
    /// `format` (3 bytes a synapse for int8, 4 for int21).
    List {
        /// The projection's weight format.
        format: s2_proto::WeightFormat,
        /// Per source neuron, its synapses.
        rows: Vec<Vec<(u8, i32, u8)>>,
    },
}

/// One population-table entry: spikes whose key matches `key` under `mask`.
#[derive(Debug, Clone, PartialEq)]
pub struct TableEntry {
    /// Routing key of the source PE (its PE index << 8, neuron bits zero).
    pub key: u32,
    /// Bits of an incoming key that must equal `key`; `KEY_PE_MASK` selects the source PE.
    pub mask: u32,
    /// Synaptic channel the weights feed: 0 exc, 1 inh, 2 gain.
    pub channel: u8,
    /// Weight (its projection's format, at most 21 bits) and delay of structured rows (lists
    /// carry their own).
    pub weight: i32,
    /// Delay in ticks (0..=7) of structured rows: a spike at tick t arrives at tick t + 1 + delay.
    pub delay: u8,
    /// Which local neurons each source neuron reaches.
    pub row: Row,
}

/// A neuron's values, or one value for every neuron.
#[derive(Debug, Clone, PartialEq)]
pub enum Values<T> {
    /// One value for every neuron, stored once.
    Uniform(T),
    /// One value per neuron, indexed by local neuron.
    Each(Vec<T>),
}

impl<T: Copy> Values<T> {
    /// The value of local neuron `i`.
    pub fn get(&self, i: usize) -> T {
        match self {
            Values::Uniform(v) => *v,
            Values::Each(v) => v[i],
        }
    }
}

/// A source program, run by a source PE each tick.
#[derive(Debug, Clone, PartialEq)]
pub enum Program {
    /// Stored spikes, sorted: `step << 8 | neuron`. Costs 4 bytes per spike.
    Stored(Vec<u32>),
    /// Periodic segments `[from, to)` with per-neuron ISI and phase (MODEL.md's schedule rule).
    Periodic(Vec<(u32, u32, Values<u32>, Values<u32>)>),
    /// Counter-based Poisson with per-neuron thresholds; neuron i of this PE is neuron
    /// `first + i` of its population, which is what the PRNG draws for.
    Poisson {
        /// Seed of the job's Poisson generator (MODEL.md `draw`).
        seed: u64,
        /// First tick at which the generator may fire.
        start: u32,
        /// Tick at which it stops firing (exclusive; `u32::MAX` when the generator has no stop).
        stop: u32,
        /// Population index of this PE's local neuron 0, the `i` the PRNG draws for.
        first: u32,
        /// Per-neuron firing thresholds, `floor(p * 2^32)` (MODEL.md `threshold`).
        thresholds: Values<u64>,
        /// `poisson_refractory`: each neuron's dead time after a spike of this program (its state
        /// then holds, per neuron, the tick from which it may fire again).
        refractory: Option<Values<u32>>,
    },
}

/// Where the PE records and what.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Recording {
    /// Whether the PE writes a spike bitfield to DRAM each tick.
    pub spikes: bool,
    /// Local indices of neurons whose voltage is recorded.
    pub voltages: Vec<u8>,
    /// DRAM address of the spike bitfields: per tick, ceil(n/32) words.
    pub spike_address: u64,
    /// DRAM address of the voltages: per tick, one f32 per recorded neuron.
    pub voltage_address: u64,
    /// DRAM address of the PE's spike count so far (a u64, all its neurons), kept up to date
    /// each tick where the spikes are not recorded: the chip counts what it does not store.
    pub count_address: u64,
}

impl Recording {
    /// Bytes of one tick's spike bitfield for `n` neurons: ceil(n/32) u32 words.
    pub fn spike_bytes_per_tick(n: usize) -> u64 {
        n.div_ceil(32) as u64 * 4
    }
}

/// An injected current on a neuron PE (MODEL.md §6b) and the local neurons it reaches.
#[derive(Debug, Clone, PartialEq)]
pub struct Current {
    /// Local indices of the neurons it reaches.
    pub targets: Vec<u8>,
    /// Its value at each tick.
    pub source: CurrentSource,
}

/// The value of an injected current at each tick; `stop` is exclusive, `u32::MAX` for none.
#[derive(Debug, Clone, PartialEq)]
pub enum CurrentSource {
    /// Piecewise constant: from each (tick, amplitude) on, that amplitude; 0 before the first.
    Steps(Vec<(u32, f32)>),
    /// `offset + amplitude·sine(phase + frequency·(t − start))` over `[start, stop)`.
    Sine {
        /// The sine's amplitude.
        amplitude: f32,
        /// Added while on.
        offset: f32,
        /// Turns per tick, in 2⁻³² of a turn.
        frequency: u32,
        /// The phase at `start`, in 2⁻³² of a turn.
        phase: u32,
        /// First tick.
        start: u32,
        /// Exclusive end tick.
        stop: u32,
    },
    /// `mean + stdev·normal(seed, first + i, (t − start) div interval)` over `[start, stop)`.
    Noise {
        /// The mean.
        mean: f32,
        /// The standard deviation.
        stdev: f32,
        /// Seed of the draws.
        seed: u64,
        /// Ticks a draw holds.
        interval: u32,
        /// First tick.
        start: u32,
        /// Exclusive end tick.
        stop: u32,
        /// Population index of the PE's local neuron 0, the `i` the draws are for.
        first: u32,
    },
}

/// What a PE runs: neurons with their parameters and population table, or spike-source programs.
#[derive(Debug, Clone, PartialEq)]
pub enum Body {
    /// A neuron PE.
    Neurons {
        /// Neuron model of every neuron on the PE.
        model: Model,
        /// Parameter records of the PE's neurons (parameters region).
        params: Values<NeuronRecord>,
        /// Population-table entries that route incoming spikes to these neurons.
        table: Vec<TableEntry>,
        /// The currents injected into the PE's neurons (stimulus region), `None` where the
        /// population has none: its bias is then not flushed (MODEL.md §6b).
        currents: Option<Vec<Current>>,
    },
    /// A spike-source PE.
    Sources {
        /// Source programs (stimulus region); a neuron fires at a tick if any program fires it.
        programs: Vec<Program>,
    },
}

impl Body {
    /// The model of the PE's neurons: a source PE's are `spike_source`.
    pub fn model(&self) -> Model {
        match self {
            Body::Neurons { model, .. } => *model,
            Body::Sources { .. } => Model::SpikeSource,
        }
    }
}

/// Everything one PE needs to run.
#[derive(Debug, Clone, PartialEq)]
pub struct PeImage {
    /// The PE (dense board index: user PE `pe % 148` of chip `pe / 148`).
    pub pe: u16,
    /// Neurons on this PE (at most 256).
    pub neurons: u16,
    /// Ticks to run (timer region).
    pub steps: u32,
    /// Keys of this PE's spikes are `routing_key | neuron`.
    pub routing_key: u32,
    /// The neuron or source part of the image; shared, because jobs of one network share it
    /// (the image cache compares and keeps it without copying).
    pub body: std::sync::Arc<Body>,
    /// What the PE records to DRAM (recording region).
    pub recording: Recording,
}

impl PeImage {
    /// Whether `other` is this image but for its run length and recording addresses (a body
    /// shared by both is not compared again).
    pub fn same_but_run(&self, other: &PeImage) -> bool {
        self.pe == other.pe
            && self.neurons == other.neurons
            && self.routing_key == other.routing_key
            && self.recording.spikes == other.recording.spikes
            && self.recording.voltages == other.recording.voltages
            && (std::sync::Arc::ptr_eq(&self.body, &other.body) || self.body == other.body)
    }
}

/// Why bytes read from SRAM are not a valid PE image.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImageError {
    /// The image, or one of its regions, ends before the decoder has read what it needs.
    #[error("image ends inside the {region} region (at byte {offset})")]
    Truncated {
        /// Name of the region being read.
        region: &'static str,
        /// Byte offset where bytes ran out: within the region, or the region's SRAM offset if it lies past the image.
        offset: usize,
    },
    /// A region starts before the end of the one before it (or of the header).
    #[error("the {region} region at byte {offset} overlaps the region before it")]
    Overlap {
        /// Name of the region that starts too early.
        region: &'static str,
        /// Its offset in SRAM.
        offset: usize,
    },
    /// The first u32 is not `IMAGE_MAGIC`; holds the value found.
    #[error("not a PE image (magic {0:#010x})")]
    BadMagic(u32),
    /// The header's version is not `IMAGE_VERSION`; holds the version found.
    #[error("image version {0} is not supported")]
    BadVersion(u16),
    /// A code byte (PE kind, model, row kind or program kind) has no meaning.
    #[error("unknown {what} code {code}")]
    BadCode {
        /// Which kind of code: "PE kind", "model", "row", "program" or "current".
        what: &'static str,
        /// The unknown code byte.
        code: u8,
    },
}

/// Offsets and lengths of every region of an image.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    /// Every region as (region, byte offset in SRAM, length in bytes), in SRAM order, state last.
    pub regions: Vec<(Region, usize, usize)>,
}

impl Layout {
    /// Bytes the PE's SRAM must hold, state included.
    pub fn total(&self) -> usize {
        self.regions.last().map_or(0, |&(_, offset, len)| offset + len)
    }
    /// Bytes the loader writes (everything but the state).
    pub fn written(&self) -> usize {
        self.regions.iter().filter(|r| r.0 != Region::State).map(|r| r.1 + r.2).max().unwrap_or(0)
    }
    /// The longest region other than the header, with its length in bytes (named when an image is over budget).
    pub fn largest(&self) -> (Region, usize) {
        self.regions.iter().filter(|r| r.0 != Region::Header).map(|&(r, _, l)| (r, l)).max_by_key(|r| r.1).unwrap()
    }
    /// Bytes by which the image, state included, exceeds `SRAM_BYTES_PER_PE`; None when it fits.
    pub fn over_budget(&self) -> Option<usize> {
        self.total().checked_sub(SRAM_BYTES_PER_PE).filter(|&over| over > 0)
    }
}

mod bytes;
#[cfg(test)]
mod tests;

pub use bytes::{decode, encode, encode_laid_out, layout, patch_run};
