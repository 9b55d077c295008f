//! Map a job onto the chip: split populations into PE slices, place them, and compile each PE's
//! memory image (routing, parameters, population table, synapse rows, stimulus, recording).
//! The memory estimate is `image::layout` of the very images the loader writes.

use crate::board::BoardKind;
use crate::chip::{spike_key, KEY_PE_MASK, MAX_NEURONS_PER_PE, PES_USER, SRAM_BYTES_PER_PE};
use crate::image::{
    self, Body, Current, CurrentSource, NeuronRecord, PeImage, Program, Recording, Row, TableEntry, Values,
};
use crate::routing::{Net, RouterTables, RoutingError};
use s2_proto::mapping::{MappingReport, PopulationMapping};
use s2_proto::model::{periodic_fires, poisson_fires, poisson_fires_after, poisson_threshold};
use s2_proto::{Connector, CurrentInjection, Generator, Job, Model, ValidJob, VoltageRecord};

mod compile;
use compile::*;

/// How spike sources reach the chip.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StimulusMode {
    /// Periodic, schedule and Poisson generators run on their PE from a few parameters; only
    /// `times` lists are stored.
    Procedural,
    /// Every source spike is precomputed and stored in SRAM (4 bytes each), as the paper did.
    Stored,
}

/// Choices the mapper makes that the job does not fix.
#[derive(Debug, Clone, Copy)]
pub struct MapOptions {
    /// How spike sources reach the chip.
    pub stimulus: StimulusMode,
    /// Most neurons placed on one PE (clamped to 1..=256; default 250).
    pub max_neurons_per_pe: u32,
    /// Give the chip's spare PEs to populations with all-to-all inputs, which shortens their
    /// per-PE work (default); off, every population takes as few PEs as fit, so that other
    /// jobs can share the chip run. Spare PEs are those of the chips the job needs anyway: a
    /// job never spreads onto a chip it would not otherwise use.
    pub spread: bool,
    /// The board mapped onto.
    pub board: BoardKind,
    /// Entries a chip's router holds (default the chip's, `board::ROUTER_ENTRIES`); a mapping
    /// whose tables need more has them compressed.
    pub router_entries: usize,
}

impl Default for MapOptions {
    fn default() -> Self {
        MapOptions {
            stimulus: StimulusMode::Procedural,
            max_neurons_per_pe: MAX_NEURONS_PER_PE,
            spread: true,
            board: BoardKind::OneChip,
            router_entries: crate::board::ROUTER_ENTRIES,
        }
    }
}

/// Why a job cannot be mapped onto the chip.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MapError {
    /// A PE's image does not fit its SRAM and its population cannot be split further.
    #[error("PE {pe} ({population}[{start}..{end}]): {region} region is {region_bytes} bytes; the image needs {total} bytes, {over} over the {budget}-byte SRAM budget, and the population cannot be split further")]
    OverBudget {
        /// The PE whose image is too large.
        pe: u16,
        /// Name of the population placed on it.
        population: String,
        /// First neuron of the slice (population index).
        start: u32,
        /// End of the slice (exclusive, population index).
        end: u32,
        /// Name of the image's largest region.
        region: &'static str,
        /// Length of that region in bytes.
        region_bytes: usize,
        /// Bytes the whole image needs, state included.
        total: usize,
        /// Bytes by which `total` exceeds `budget`.
        over: usize,
        /// SRAM bytes per PE available to an application (`SRAM_BYTES_PER_PE`).
        budget: usize,
    },
    /// The job needs more PEs than the board has for users.
    #[error("population {population} does not fit: the job needs {needed} PEs; a board of {} has {available} for users", board.describe())]
    TooManyPes {
        /// The first population, in the network's order, whose PEs are beyond the board's.
        population: String,
        /// PEs the job needs.
        needed: usize,
        /// The board mapped onto.
        board: BoardKind,
        /// Its user PEs.
        available: usize,
    },
    /// The chips' routers cannot carry the job's spikes.
    #[error("routing: {0}")]
    Routing(#[from] RoutingError),
    /// The run is too long for stored spikes, whose step field is 24 bits.
    #[error("population {population}: {steps} steps do not fit the 24-bit step field of stored spikes")]
    TooManySteps {
        /// Name of the spike-source population.
        population: String,
        /// The run's step count (at least 2^24).
        steps: u32,
    },
}

/// A contiguous range of one population's neurons on one PE.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Slice {
    /// Index of the population in the network's order.
    pub population: usize,
    /// First neuron of the slice (population index).
    pub start: u32,
    /// End of the slice (exclusive, population index).
    pub end: u32,
    /// The PE the slice is placed on.
    pub pe: u16,
}

impl Slice {
    /// Neurons in the slice.
    pub fn len(&self) -> u32 {
        self.end - self.start
    }
    /// Whether the slice holds no neurons.
    pub fn is_empty(&self) -> bool {
        self.end == self.start
    }
}

/// A job compiled for the chip.
#[derive(Debug, Clone)]
pub struct Mapping {
    /// Every slice, one per PE, in PE order.
    pub slices: Vec<Slice>,
    /// The image of each slice's PE, in slice order.
    pub images: Vec<PeImage>,
    /// Ticks the job runs.
    pub steps: u32,
    /// Bytes of SRAM each image needs (state included), in image order.
    pub sram_bytes: Vec<usize>,
    /// What carries the images' spikes to the PEs that take them (`routing::build`), in image
    /// order: one net per image, or one per block of its neurons where blocks reach different
    /// PEs.
    pub nets: Vec<Net>,
    /// The board the mapping is for.
    pub board: BoardKind,
    /// Entries a chip's router holds, for its tables (`MapOptions::router_entries`).
    pub router_entries: usize,
}

impl MapError {
    /// The population the error names, if it names one.
    pub fn population(&self) -> Option<&str> {
        match self {
            MapError::OverBudget { population, .. }
            | MapError::TooManyPes { population, .. }
            | MapError::TooManySteps { population, .. } => Some(population),
            MapError::Routing(_) => None,
        }
    }
}

impl Mapping {
    /// Where `job`'s populations sit and what memory they take (`job` is the one mapped).
    pub fn report(&self, job: &Job) -> MappingReport {
        let populations = job
            .network
            .populations
            .iter()
            .enumerate()
            .map(|(p, pop)| {
                let (mut pes, mut neurons_per_pe, mut largest_pe_bytes) = (0, 0, 0);
                for (slice, &bytes) in self.slices.iter().zip(&self.sram_bytes).filter(|(s, _)| s.population == p) {
                    pes += 1;
                    neurons_per_pe = neurons_per_pe.max(slice.len());
                    largest_pe_bytes = largest_pe_bytes.max(bytes as u32);
                }
                PopulationMapping { name: pop.name.clone(), pes, neurons_per_pe, largest_pe_bytes }
            })
            .collect();
        MappingReport {
            board: self.board.name().to_string(),
            chips: self.chips() as u32,
            pes: self.slices.len() as u32,
            user_pes: self.board.user_pes() as u32,
            sram_bytes_per_pe: SRAM_BYTES_PER_PE as u32,
            largest_pe_bytes: self.sram_bytes.iter().copied().max().unwrap_or(0) as u32,
            dram_bytes: self.dram_bytes(),
            populations,
        }
    }

    /// Image `k`'s PE and what it holds, as `PE 12 (readout[40..57])`; `job` is the one mapped.
    pub fn describe_pe(&self, job: &Job, k: usize) -> String {
        let slice = self.slices[k];
        let population = &job.network.populations[slice.population].name;
        format!("PE {} ({population}[{}..{}])", self.images[k].pe, slice.start, slice.end)
    }

    /// How many of the board's chips the mapping uses.
    pub fn chips(&self) -> usize {
        let chips: std::collections::BTreeSet<usize> =
            self.slices.iter().map(|s| crate::board::Layout::place(s.pe).0).collect();
        chips.len()
    }

    /// The PEs the mapping uses, in image order.
    pub fn pes(&self) -> Vec<u16> {
        self.images.iter().map(|i| i.pe).collect()
    }

    /// The router tables of every chip of the board that carry this mapping's spikes.
    pub fn router_tables(&self) -> Result<RouterTables, RoutingError> {
        crate::routing::build(&self.board.layout(), &self.nets, self.router_entries)
    }

    /// DRAM bytes the recordings take, from address 0 (before any [`Mapping::relocated`]).
    pub fn dram_bytes(&self) -> u64 {
        self.images
            .iter()
            .map(|image| {
                let r = &image.recording;
                let steps = image.steps as u64;
                let spikes =
                    r.spikes.then(|| r.spike_address + Recording::spike_bytes_per_tick(image.neurons as usize) * steps);
                let voltages =
                    (!r.voltages.is_empty()).then(|| r.voltage_address + 4 * r.voltages.len() as u64 * steps);
                (r.count_address + 8).max(spikes.unwrap_or(0)).max(voltages.unwrap_or(0))
            })
            .max()
            .unwrap_or(0)
    }

    /// This mapping moved to the PEs from `first_pe` on and the DRAM from `dram_base` on: every
    /// PE number, routing key, population-table key, route and recording address shifted
    /// alike, so the job computes exactly what it did where it was.
    pub fn relocated(&self, first_pe: u16, dram_base: u64) -> Mapping {
        let shift_key = |key: u32| key + spike_key(first_pe, 0);
        let images = self
            .images
            .iter()
            .map(|image| {
                let body = match &*image.body {
                    Body::Neurons { model, params, table, currents } => Body::Neurons {
                        model: *model,
                        params: params.clone(),
                        table: table.iter().map(|e| TableEntry { key: shift_key(e.key), ..e.clone() }).collect(),
                        currents: currents.clone(),
                    }
                    .into(),
                    Body::Sources { .. } => image.body.clone(),
                };
                let r = &image.recording;
                let recording = Recording {
                    count_address: r.count_address + dram_base,
                    spike_address: if r.spikes { r.spike_address + dram_base } else { 0 },
                    voltage_address: if r.voltages.is_empty() { 0 } else { r.voltage_address + dram_base },
                    ..r.clone()
                };
                PeImage {
                    pe: image.pe + first_pe,
                    routing_key: shift_key(image.routing_key),
                    body,
                    recording,
                    ..*image
                }
            })
            .collect();
        let slices = self.slices.iter().map(|s| Slice { pe: s.pe + first_pe, ..*s }).collect();
        let nets = self
            .nets
            .iter()
            .map(|net| Net {
                source: net.source + first_pe,
                key: shift_key(net.key),
                mask: net.mask,
                targets: net.targets.iter().map(|pe| pe + first_pe).collect(),
            })
            .collect();
        Mapping {
            slices,
            images,
            steps: self.steps,
            sram_bytes: self.sram_bytes.clone(),
            nets,
            board: self.board,
            router_entries: self.router_entries,
        }
    }
}

/// Several jobs' mappings on one board: each moved to PEs and DRAM of its own, in order (no
/// routing key reaches across jobs: each job's keys and routes name only its own PEs). `None`
/// when they need more PEs or DRAM than the board has, or were mapped for different boards.
pub fn pack(mappings: &[Mapping]) -> Option<Vec<Mapping>> {
    let (mut first_pe, mut dram_base) = (0usize, 0u64);
    let mut packed = Vec::with_capacity(mappings.len());
    let board = mappings.first()?.board;
    for mapping in mappings {
        if mapping.board != board || first_pe + mapping.images.len() > board.user_pes() {
            return None;
        }
        packed.push(mapping.relocated(first_pe as u16, dram_base));
        first_pe += mapping.images.len();
        // Each job's recordings start on a 64 KiB boundary.
        dram_base += mapping.dram_bytes().next_multiple_of(1 << 16);
    }
    // One chip's table has an entry per sending PE at most, 148 of its 1024: it always fits, and
    // packing asks this of many candidate mixes.
    let routed = || chip_run(&packed).router_tables().is_ok();
    (dram_base <= crate::chip::DRAM_BYTES && (board == BoardKind::OneChip || routed())).then_some(packed)
}

/// What the chip runs for packed jobs: every image, as long as the longest job (a PE whose
/// own job has ended idles). Its slices are the jobs' own, which index each job's populations:
/// read each job back with its own part of the pack.
pub fn chip_run(packed: &[Mapping]) -> Mapping {
    Mapping {
        slices: packed.iter().flat_map(|m| m.slices.iter().copied()).collect(),
        images: packed.iter().flat_map(|m| m.images.iter().cloned()).collect(),
        steps: packed.iter().map(|m| m.steps).max().unwrap_or(0),
        sram_bytes: packed.iter().flat_map(|m| m.sram_bytes.iter().copied()).collect(),
        nets: packed.iter().flat_map(|m| m.nets.iter().cloned()).collect(),
        board: packed.first().map_or(BoardKind::OneChip, |m| m.board),
        router_entries: packed.iter().map(|m| m.router_entries).min().unwrap_or(crate::board::ROUTER_ENTRIES),
    }
}

/// Compile `job` for the chip, splitting populations further until every PE fits its SRAM.
pub fn map(job: &ValidJob, options: &MapOptions) -> Result<Mapping, MapError> {
    let pops = &job.network.populations;
    let cap = options.max_neurons_per_pe.clamp(1, crate::chip::MAX_NEURONS_PER_PE_HARD);
    // The job's own placement lowers the cap of its populations, never raises it.
    let cap_of = |p: &s2_proto::Population| {
        job.placement
            .iter()
            .find(|place| place.population == p.name)
            .map_or(cap, |place| cap.min(place.max_neurons_per_pe))
    };
    let mut pieces: Vec<u32> = pops.iter().map(|p| p.size.div_ceil(cap_of(p))).collect();
    let spread = if options.spread { spread(job, &pieces, options) } else { pieces.clone() };
    // First try the spread placement; if a PE overflows, fall back to the dense one and split
    // whatever overflows.
    if let Some(mapping) = build(job, &spread, options).ok().and_then(|m| routed(m).ok()) {
        return Ok(mapping);
    }
    loop {
        match build(job, &pieces, options) {
            Ok(mapping) => return routed(mapping),
            Err(BuildError::Map(e)) => return Err(e),
            Err(BuildError::Over { population, error }) => {
                let needed: usize = pieces.iter().map(|&n| n as usize).sum::<usize>() + 1;
                if pieces[population] >= pops[population].size {
                    return Err(error);
                }
                if needed > options.board.user_pes() {
                    let name = &pops[population].name;
                    return Err(too_many(name, needed, options.board));
                }
                pieces[population] += 1;
            }
        }
    }
}

enum BuildError {
    Map(MapError),
    /// A PE of `population` overflows; splitting it further may help.
    Over {
        population: usize,
        error: MapError,
    },
}

fn slices_of(job: &Job, pieces: &[u32]) -> Vec<Slice> {
    let mut slices = Vec::new();
    let mut pe = 0u16;
    for (p, pop) in job.network.populations.iter().enumerate() {
        let per = pop.size.div_ceil(pieces[p]);
        let mut start = 0;
        while start < pop.size {
            let end = (start + per).min(pop.size);
            slices.push(Slice { population: p, start, end, pe });
            pe += 1;
            start = end;
        }
    }
    slices
}

fn build(job: &Job, pieces: &[u32], options: &MapOptions) -> Result<Mapping, BuildError> {
    let slices = slices_of(job, pieces);
    if let Some(beyond) = slices.get(options.board.user_pes()) {
        let name = &job.network.populations[beyond.population].name;
        return Err(BuildError::Map(too_many(name, slices.len(), options.board)));
    }
    let steps = job.run.steps;
    let mut dram = 0u64;
    let mut images = Vec::new();
    let mut sram_bytes = Vec::new();
    for slice in &slices {
        let image = compile(job, &slices, slice, options, &mut dram).map_err(BuildError::Map)?;
        let layout = image::layout(&image);
        if let Some(over) = layout.over_budget() {
            let (region, region_bytes) = layout.largest();
            return Err(BuildError::Over {
                population: slice.population,
                error: MapError::OverBudget {
                    pe: slice.pe,
                    population: job.network.populations[slice.population].name.clone(),
                    start: slice.start,
                    end: slice.end,
                    region: region.name(),
                    region_bytes,
                    total: layout.total(),
                    over,
                    budget: SRAM_BYTES_PER_PE,
                },
            });
        }
        sram_bytes.push(layout.total());
        images.push(image);
    }
    let nets = nets_of(&images);
    Ok(Mapping {
        slices,
        images,
        steps,
        sram_bytes,
        nets,
        board: options.board,
        router_entries: options.router_entries,
    })
}

/// `mapping`, once its spikes are known to fit the chips' routers.
fn routed(mapping: Mapping) -> Result<Mapping, MapError> {
    mapping.router_tables()?;
    Ok(mapping)
}

fn too_many(population: &str, needed: usize, board: BoardKind) -> MapError {
    MapError::TooManyPes { population: population.to_string(), needed, board, available: board.user_pes() }
}

/// A sending PE's spikes are routed by blocks of this many of its neurons: a PE receives the
/// spikes of the blocks that reach its neurons, not every spike of a sender whose slice only
/// overlaps its own (a source slice of 42 feeding `one_to_one` receivers of 21 would otherwise
/// send each of them twice the spikes it takes, or four times where the slices do not align).
const BLOCK: usize = 8;

/// Which of a sender's `neurons` reach a PE of `receivers` neurons by `row`.
fn reach(row: &Row, neurons: usize, receivers: u32) -> impl Iterator<Item = usize> + '_ {
    (0..neurons).filter(move |&j| match row {
        Row::OneToOne { offset } => (0..receivers as i64).contains(&(j as i64 + *offset as i64)),
        Row::RingShift { src_start, post_start, pop_size, shift } => {
            let global = (*src_start as u64 + j as u64 + *shift as u64) % *pop_size as u64;
            (*post_start as u64..*post_start as u64 + receivers as u64).contains(&global)
        }
        Row::AllToAll { .. } => true,
        Row::List { rows, .. } => !rows[j].is_empty(),
    })
}

/// The nets that carry each image's spikes to the PEs whose population table takes them, in
/// image order: per sender, its blocks of neurons by the PEs they reach, merged into aligned
/// blocks as large as reach the same PEs (one net for the whole PE where all do).
fn nets_of(images: &[PeImage]) -> Vec<Net> {
    let senders: std::collections::HashMap<u32, usize> =
        images.iter().map(|image| (image.routing_key, image.neurons as usize)).collect();
    // Per sending key, per block of its neurons, the PEs it reaches.
    let mut blocks: std::collections::HashMap<u32, Vec<Vec<u16>>> = std::collections::HashMap::new();
    for image in images {
        let Body::Neurons { table, .. } = &*image.body else { continue };
        for entry in table {
            let Some(&neurons) = senders.get(&entry.key) else { continue };
            let reached = blocks.entry(entry.key).or_insert_with(|| vec![Vec::new(); neurons.div_ceil(BLOCK)]);
            for j in reach(&entry.row, neurons, image.neurons as u32) {
                if reached[j / BLOCK].last() != Some(&image.pe) {
                    reached[j / BLOCK].push(image.pe);
                }
            }
        }
    }
    let mut nets = Vec::with_capacity(images.len());
    for image in images {
        let mut reached = blocks.remove(&image.routing_key).unwrap_or_default();
        reached.iter_mut().for_each(|targets| {
            targets.sort_unstable();
            targets.dedup();
        });
        // Every block slot of the key's 256 neurons; those past the PE's neurons never spike.
        let mut slots: Vec<Option<Vec<u16>>> = reached.into_iter().map(Some).collect();
        slots.resize(256 / BLOCK, None);
        match merge(image.pe, image.routing_key, &slots, 0, &mut nets) {
            Merged::Same(targets) => nets.push(Net::whole(image.pe, image.routing_key, targets)),
            Merged::Beyond => nets.push(Net::whole(image.pe, image.routing_key, Vec::new())),
            Merged::Split => {}
        }
    }
    nets
}

/// What an aligned run of a sender's block slots reaches.
enum Merged {
    /// Only slots past its neurons: anyone's.
    Beyond,
    /// These PEs, from every block.
    Same(Vec<u16>),
    /// Different PEs; its nets are written.
    Split,
}

/// Merge `slots` (an aligned power-of-two run from slot `first`) into nets of aligned blocks
/// that each reach one set of PEs, writing the nets of runs that are split.
fn merge(pe: u16, key: u32, slots: &[Option<Vec<u16>>], first: usize, nets: &mut Vec<Net>) -> Merged {
    if let [slot] = slots {
        return slot.clone().map_or(Merged::Beyond, Merged::Same);
    }
    let half = slots.len() / 2;
    let low = merge(pe, key, &slots[..half], first, nets);
    let high = merge(pe, key, &slots[half..], first + half, nets);
    match (low, high) {
        (Merged::Beyond, other) | (other, Merged::Beyond) => other,
        (Merged::Same(a), Merged::Same(b)) if a == b => Merged::Same(a),
        (low, high) => {
            for (part, at) in [(low, first), (high, first + half)] {
                if let Merged::Same(targets) = part {
                    let mask = KEY_PE_MASK | (0xFF & !((half * BLOCK) as u32 - 1));
                    nets.push(Net { source: pe, key: key | (at * BLOCK) as u32, mask, targets });
                }
            }
            Merged::Split
        }
    }
}

/// Instructions per tick of one of population `p`'s neurons on its PE (`budget`): a neuron's
/// update, or a source's programs.
fn work_per_neuron(job: &Job, p: usize) -> u32 {
    let pop = &job.network.populations[p];
    match pop.model {
        Model::SpikeSource => job
            .stimulus
            .iter()
            .filter(|s| s.population == pop.name)
            .flat_map(|s| &s.generators)
            .map(crate::budget::source)
            .sum::<u32>()
            .max(1),
        model => crate::budget::neuron_update(model),
    }
}

/// PEs per population when the spare PEs of the chips the job needs anyway are given out: each
/// spare PE goes to the population whose PEs carry the most work (neurons times `budget`), so
/// the slowest PE, which sets the chip's tick, has as little as it can. The paper spreads its WTA
/// over as many PEs as possible for the same reason; spreading every population also spreads the
/// spikes received, since each PE receives only the spikes that reach its own neurons. Spare PEs
/// that would not shorten the busiest PE's work are left to other jobs.
fn spread(job: &Job, pieces: &[u32], options: &MapOptions) -> Vec<u32> {
    let pops = &job.network.populations;
    let dense: usize = pieces.iter().map(|&n| n as usize).sum();
    let chips_needed = dense.div_ceil(PES_USER).max(1) * PES_USER;
    let spare = chips_needed.min(options.board.user_pes()).saturating_sub(dense);
    let mut spread = pieces.to_vec();
    let work: Vec<u32> = (0..pops.len()).map(|p| work_per_neuron(job, p)).collect();
    let load = |p: usize, pes: u32| pops[p].size.div_ceil(pes) * work[p];
    for _ in 0..spare {
        // Once the busiest population has a PE per neuron, more PEs would not shorten the tick.
        match (0..pops.len()).max_by_key(|&p| (load(p, spread[p]), p)) {
            Some(p) if spread[p] < pops[p].size => spread[p] += 1,
            _ => break,
        }
    }
    spread
}

/// `mapping`, made for a job with the same network and options, re-derived for `job`: the same
/// placement, tables and parameters, with `job`'s run length, source programs and DRAM
/// addresses. `None` when a PE would no longer fit its SRAM (a longer stored stimulus, say):
/// map afresh then.
pub fn remap(mapping: &Mapping, job: &ValidJob, options: &MapOptions) -> Result<Option<Mapping>, MapError> {
    let mut dram = 0u64;
    let mut images = Vec::with_capacity(mapping.images.len());
    let mut sram_bytes = Vec::with_capacity(mapping.images.len());
    for ((slice, cached), &bytes) in mapping.slices.iter().zip(&mapping.images).zip(&mapping.sram_bytes) {
        let recording = recording(job, slice, &mut dram);
        match &*cached.body {
            Body::Sources { .. } => {
                let body = Body::Sources { programs: programs(job, slice, options)? }.into();
                let image = PeImage { steps: job.run.steps, body, recording, ..*cached };
                let layout = image::layout(&image);
                if layout.over_budget().is_some() {
                    return Ok(None);
                }
                sram_bytes.push(layout.total());
                images.push(image);
            }
            // A neuron PE's regions keep their lengths: only the run length and addresses change.
            Body::Neurons { .. } => {
                sram_bytes.push(bytes);
                images.push(PeImage { steps: job.run.steps, body: cached.body.clone(), recording, ..*cached });
            }
        }
    }
    Ok(Some(Mapping {
        slices: mapping.slices.clone(),
        images,
        steps: job.run.steps,
        sram_bytes,
        nets: mapping.nets.clone(),
        board: mapping.board,
        router_entries: mapping.router_entries,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use s2_engine::seqgen::{design, SeqGenParams};

    fn seqgen(nodes: u32) -> ValidJob {
        s2_proto::validate(&design(&SeqGenParams::sized(nodes, 50)).unwrap().job, &s2_proto::Limits::default()).unwrap()
    }

    /// The PEs a spike of `image`'s neuron `j` reaches by `mapping`'s nets (one net matches).
    fn delivered(mapping: &Mapping, image: &PeImage, j: u32) -> Vec<u16> {
        let key = image.routing_key | j;
        let matching: Vec<&Net> =
            mapping.nets.iter().filter(|n| n.source == image.pe && key & n.mask == n.key).collect();
        assert_eq!(matching.len(), 1, "neuron {j} of PE {}: {matching:?}", image.pe);
        matching[0].targets.clone()
    }

    #[test]
    fn a_spike_goes_only_to_the_pes_its_block_reaches() {
        let mapping = map(&seqgen(512), &MapOptions::default()).unwrap();
        let (mut sent, mut whole) = (0, 0);
        for image in &mapping.images {
            // Per local neuron, the PEs whose table takes its spike to one of their neurons.
            let reached: Vec<Vec<u16>> = (0..image.neurons as usize)
                .map(|j| {
                    let takes = |receiver: &&PeImage| match &*receiver.body {
                        Body::Neurons { table, .. } => table.iter().any(|e| {
                            e.key == image.routing_key
                                && reach(&e.row, image.neurons as usize, receiver.neurons as u32).any(|r| r == j)
                        }),
                        Body::Sources { .. } => false,
                    };
                    mapping.images.iter().filter(takes).map(|r| r.pe).collect()
                })
                .collect();
            let receivers: std::collections::BTreeSet<u16> = reached.iter().flatten().copied().collect();
            for j in 0..image.neurons as usize {
                let got = delivered(&mapping, image, j as u32);
                let block: std::collections::BTreeSet<u16> = reached
                    [j / BLOCK * BLOCK..((j / BLOCK + 1) * BLOCK).min(reached.len())]
                    .iter()
                    .flatten()
                    .copied()
                    .collect();
                assert!(reached[j].iter().all(|pe| got.contains(pe)), "PE {} neuron {j}: {got:?}", image.pe);
                assert!(
                    got.iter().all(|pe| block.contains(pe)),
                    "PE {} neuron {j}: {got:?} beyond {block:?}",
                    image.pe
                );
                if matches!(&*image.body, Body::Sources { .. }) {
                    sent += got.len();
                    whole += receivers.len();
                }
            }
        }
        // The sources' spikes, against sending each to every PE that takes any of its sender's:
        // less than half (2,680 of 6,144).
        assert!(sent * 2 < whole, "{sent} deliveries against {whole}");
        assert!(mapping.router_tables().unwrap().entries() <= crate::board::ROUTER_ENTRIES);
    }

    #[test]
    fn spare_pes_go_to_the_busiest_populations() {
        let job = seqgen(512);
        let mapping = map(&job, &MapOptions::default()).unwrap();
        // The chip's spare PEs are used, but for the odd one that slices of equal size leave.
        assert!(mapping.images.len() >= PES_USER - 2, "{} PEs", mapping.images.len());
        // The busiest PE carries within two neurons of an even share of the work.
        let loads: Vec<u32> = mapping.slices.iter().map(|s| s.len() * work_per_neuron(&job, s.population)).collect();
        let even = loads.iter().sum::<u32>().div_ceil(PES_USER as u32);
        let most = *loads.iter().max().unwrap();
        assert!(most <= even + 2 * crate::budget::neuron_update(Model::Lif), "{most} against an even {even}");
        // Without spreading, as few PEs as fit.
        let dense = map(&job, &MapOptions { spread: false, ..MapOptions::default() }).unwrap();
        assert_eq!(dense.images.len(), 24);
    }
}
