//! What the PE program costs on the chip's Cortex-M4F, in instructions per operation: the
//! figures `cargo bench -p s2-board --bench budget` measures on QEMU, rounded, and held to it by
//! `tests/integration/firmware_m4.rs`. The mapper gives a chip's spare PEs by them, since the
//! slowest PE sets the chip's tick; the emulator predicts every board run's time per tick by
//! them, from what each PE did in each tick (`ChipTime`).

use crate::chip::KEY_PE_MASK;
use crate::image::{Body, PeImage, Program, Row, Values};
use s2_proto::{Generator, Model};
use std::time::Duration;

/// A PE's tick before its neurons: entry, sending its spikes' bookkeeping, recording them.
pub const TICK: u64 = 178;
/// A recorded voltage, per neuron and tick.
pub const VOLTAGE: u64 = 9;
/// A PE's recording of voltages, per tick, besides each voltage's: gathering them and their DMA.
pub const VOLTAGES: u64 = 60;
/// A segment of a periodic program, per tick: finding whether it is in force.
pub const SEGMENT: u64 = 44;
/// A source's share of a tick for a periodic program, before its spikes: whether it fires.
pub const SOURCE_PERIODIC: u64 = 7;
/// A spike a source sends (a periodic or stored program's): its bit, its next tick, its send.
pub const SOURCE_SPIKE: u64 = 45;
/// A spike a source of a one-phase periodic segment sends (one interval and one phase for all
/// its sources, which fire in the same ticks: the segment's one next tick, every bit at once):
/// its send. Such a segment costs its sources nothing in the other ticks.
pub const SOURCE_ONE_PHASE_SPIKE: u64 = 27;
/// A source's share of a tick for a Poisson program: two 64-bit mixes on a 32-bit core.
pub const SOURCE_POISSON: u32 = 92;
/// A received spike, by the population-table entry that takes it, from the same PE as the PE's
/// last packet (the program keeps that PE's first entry): its entries and its one add.
pub const PACKET_ONE_TO_ONE: u64 = 70;
/// A received spike of an all-to-all entry: the channel's counter and the self exclusion (the
/// tick adds the counter to every neuron's slot when it has some).
pub const PACKET_ALL_TO_ALL: u64 = 84;
/// A received spike of a ring-shift entry.
pub const PACKET_RING_SHIFT: u64 = 95;
/// A received spike of a list entry, before its row's synapses.
pub const PACKET_LIST: u64 = 88;
/// What a received spike from another PE than the last packet's adds: the population table's
/// binary search (of 8 entries; a table's search grows by the logarithm of its entries).
pub const PACKET_SEARCH: u64 = 49;
/// A synapse of a list row.
pub const LIST_SYNAPSE: u64 = 14;

/// What having injected currents adds to each neuron of a PE in a tick: its sum cleared in its
/// record of the state region, the image's bias added, the record read there by the loop.
pub const CURRENT_NEURON: u64 = 34;
/// What a step or sine current adds for each neuron it reaches.
pub const CURRENT_TARGET: u64 = 17;
/// What a noise current adds for each neuron it reaches: its normal draw.
pub const CURRENT_NOISE_TARGET: u64 = 184;

/// One neuron's update in a tick, by model (a busy neuron: its spikes' resets and sends included).
pub fn neuron_update(model: Model) -> u32 {
    match model {
        Model::Lif | Model::LifGain => 53,
        Model::LifGated => 71,
        Model::Alif => 80,
        Model::Izhikevich | Model::LifAlpha => 98,
        Model::LifProb => 94,
        Model::QuboNeuron => 217,
        Model::LifCond => 86,
        Model::SpikeSource => 0,
    }
}

/// One source neuron's share of a tick for `generator`'s program, its spikes at the rate of its
/// busiest segment included (stored spikes cost per spike sent, not per source).
pub fn source(generator: &Generator) -> u32 {
    let periodic = |rate: f64| (SOURCE_PERIODIC as f64 + SOURCE_SPIKE as f64 * rate).round() as u32;
    match generator {
        Generator::Times(_) => 0,
        Generator::Periodic(p) => periodic(mean_rate(p.isi.values())),
        Generator::Schedule(segments) => {
            periodic(segments.iter().map(|s| mean_rate(s.isi.values())).fold(0.0, f64::max))
        }
        Generator::Poisson(_) | Generator::PoissonRefractory(_) => SOURCE_POISSON,
    }
}

/// Spikes per tick of a neuron firing every `isi` ticks (0: silenced), mean over `isis`.
fn mean_rate(isis: impl Iterator<Item = u32>) -> f64 {
    let (sum, count) = isis.fold((0.0, 0usize), |(sum, count), isi| (sum + rate(isi), count + 1));
    sum / count.max(1) as f64
}

fn rate(isi: u32) -> f64 {
    if isi == 0 {
        0.0
    } else {
        1.0 / isi as f64
    }
}

/// A PE's predicted work per tick before the spikes it receives, as the emulator counts it: a
/// fixed part, and, on a source PE, `per_spike` for each spike its programs send that tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OwnTick {
    /// Its fixed cost, its neurons' updates (their spikes included) or its programs' work before
    /// their spikes, and its recorded voltages.
    pub base: u64,
    /// What each spike it sends adds (0 on a neuron PE, whose updates include them).
    pub per_spike: u64,
}

impl OwnTick {
    /// `image`'s.
    pub fn of(image: &PeImage) -> OwnTick {
        let n = image.neurons as u64;
        let (work, per_spike) = match &*image.body {
            Body::Neurons { model, currents, .. } => {
                let injected = currents.as_ref().map_or(0, |currents| {
                    let reached = |c: &crate::image::Current| {
                        let each = match c.source {
                            crate::image::CurrentSource::Noise { .. } => CURRENT_NOISE_TARGET,
                            _ => CURRENT_TARGET,
                        };
                        each * c.targets.len() as u64
                    };
                    n * CURRENT_NEURON + currents.iter().map(reached).sum::<u64>()
                });
                (n * neuron_update(*model) as u64 + injected, 0)
            }
            Body::Sources { programs } => (
                programs
                    .iter()
                    .map(|program| match program {
                        Program::Stored(_) => 0,
                        Program::Periodic(segments) => {
                            SEGMENT * segments.len() as u64 + if one_phase(program) { 0 } else { n * SOURCE_PERIODIC }
                        }
                        Program::Poisson { .. } => n * SOURCE_POISSON as u64,
                    })
                    .sum(),
                if programs.iter().all(one_phase) { SOURCE_ONE_PHASE_SPIKE } else { SOURCE_SPIKE },
            ),
        };
        let voltages = image.recording.voltages.len() as u64;
        OwnTick { base: TICK + work + VOLTAGE * voltages + if voltages > 0 { VOLTAGES } else { 0 }, per_spike }
    }

    /// Its work in a tick where it sent `spikes`.
    pub fn with(&self, spikes: usize) -> u64 {
        self.base + self.per_spike * spikes as u64
    }
}

/// Whether `program` is periodic with one interval and one phase for all its sources in every
/// segment (the PE program's fast path: they fire in the same ticks).
fn one_phase(program: &Program) -> bool {
    let Program::Periodic(segments) = program else { return false };
    segments.iter().all(|segment| matches!(segment, (_, _, Values::Uniform(_), Values::Uniform(_))))
}

/// A PE's predicted tick before the spikes it receives, known before a run: `OwnTick`, with a
/// source PE's periodic programs sending at the rate of their busiest segment.
pub fn tick(image: &PeImage) -> u64 {
    let own = OwnTick::of(image);
    let Body::Sources { programs } = &*image.body else { return own.base };
    let spikes: f64 = programs
        .iter()
        .map(|program| match program {
            Program::Periodic(segments) => segments
                .iter()
                .map(|(_, _, isi, _)| (0..image.neurons as usize).map(|i| rate(isi.get(i))).sum::<f64>())
                .fold(0.0, f64::max),
            Program::Stored(_) | Program::Poisson { .. } => 0.0,
        })
        .sum();
    own.base + (own.per_spike as f64 * spikes).round() as u64
}

/// A spike with `key` received at `image`'s PE from the same PE as its last packet, predicted:
/// each of its population-table entries (a list's by its mean row). From another PE, it also
/// costs `PACKET_SEARCH`.
pub fn packet(image: &PeImage, key: u32) -> u64 {
    let Body::Neurons { table, .. } = &*image.body else { return 0 };
    table
        .iter()
        .filter(|entry| key & entry.mask == entry.key)
        .map(|entry| match &entry.row {
            Row::OneToOne { .. } => PACKET_ONE_TO_ONE,
            Row::AllToAll { .. } => PACKET_ALL_TO_ALL,
            Row::RingShift { .. } => PACKET_RING_SHIFT,
            Row::List { rows, .. } => {
                let synapses: usize = rows.iter().map(Vec::len).sum();
                PACKET_LIST + LIST_SYNAPSE * synapses as u64 / rows.len().max(1) as u64
            }
        })
        .sum()
}

/// The source PE of each PE's last packet, as the PE program keeps it: a packet from another PE
/// than the last also costs the population table's search (`PACKET_SEARCH`).
#[derive(Debug, Clone)]
pub struct LastSources(Vec<u32>);

impl LastSources {
    /// Before any packet, at `pes` PEs.
    pub fn new(pes: usize) -> LastSources {
        LastSources(vec![u32::MAX; pes])
    }

    /// What a packet with `key` that PE `target`'s table takes costs it beyond its entries'.
    pub fn search(&mut self, target: usize, key: u32) -> u64 {
        let source = key & KEY_PE_MASK;
        if std::mem::replace(&mut self.0[target], source) == source {
            0
        } else {
            PACKET_SEARCH
        }
    }
}

/// Share of a tick that a PE's own work may take before `s2 validate --target board` and a
/// board submission warn: the spikes it receives come on top, and take more where they come in
/// bursts.
pub const WARN_SHARE: f64 = 0.5;

/// The slowest PE of a mapping by its own work per tick (`tick`, before the spikes it receives):
/// known before a run, from the mapping alone.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OwnWork {
    /// The PE's index among the mapping's images.
    pub image: usize,
    /// Its instructions per tick.
    pub instructions: u64,
    /// Their time at the default `PeClock`, in µs.
    pub us: f64,
}

impl OwnWork {
    /// The slowest of `images` (None without images).
    pub fn slowest(images: &[PeImage]) -> Option<OwnWork> {
        let (image, instructions) = images.iter().map(tick).enumerate().max_by_key(|&(_, work)| work)?;
        Some(OwnWork { image, instructions, us: PeClock::default().seconds(instructions as f64) * 1e6 })
    }

    /// Whether it takes more than `WARN_SHARE` of a tick of `tick_us`.
    pub fn warns(&self, tick_us: f64) -> bool {
        self.us > WARN_SHARE * tick_us
    }
}

/// The Cortex-M4F's speed as a timing prediction assumes it: both are parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeClock {
    /// PE clock in MHz. Default 150, a conservative assumption: a SpiNNaker2 PE's clock is set
    /// by dynamic voltage and frequency scaling (Höppner et al. 2021, "The SpiNNaker 2 Processing
    /// Element Architecture for Hybrid Digital Neuromorphic Computing", arXiv:2103.08392); the
    /// firmware bench also prints 300 MHz.
    pub mhz: f64,
    /// Cycles per instruction. Default 1.4, an estimate for this program's mix of loads, FPU
    /// operations and branches from the Cortex-M4 Technical Reference Manual's timings: 1 cycle
    /// for integer and single-precision FPU data processing, 2 for a load or store (1 for each
    /// further pipelined one), 2–4 for a taken branch, from zero-wait-state SRAM.
    pub cycles_per_instruction: f64,
}

impl Default for PeClock {
    fn default() -> Self {
        PeClock { mhz: 150.0, cycles_per_instruction: 1.4 }
    }
}

impl PeClock {
    /// Seconds that `instructions` take.
    pub fn seconds(&self, instructions: f64) -> f64 {
        instructions * self.cycles_per_instruction / (self.mhz * 1e6)
    }
    /// Most instructions a tick of `seconds` holds.
    pub fn instructions_in(&self, seconds: f64) -> f64 {
        seconds * self.mhz * 1e6 / self.cycles_per_instruction
    }
}

/// The tick a run's predicted time is held against when it runs free: the chip runtime's
/// default timer tick (py-spinnaker2's `sys_tick_in_s`, 1 ms).
pub const DEFAULT_TICK: Duration = Duration::from_millis(1);

/// What a run's PEs were predicted to spend, in instructions: the slowest PE of each tick, which
/// sets the tick's time, and every PE, whose work costs the chip energy (`energy`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TickLoad {
    /// Ticks counted.
    pub ticks: u32,
    /// The slowest PE's predicted instructions, summed over the ticks.
    pub total: u64,
    /// Every PE's predicted instructions, summed over the PEs and the ticks.
    pub every_pe: u64,
    /// The slowest tick's.
    pub worst: u64,
    /// Which tick that was.
    pub worst_tick: u32,
    /// Ticks whose slowest PE would overrun the tick at the default `PeClock`.
    pub overruns: u32,
}

impl TickLoad {
    /// Count tick `tick`, whose slowest PE was predicted to take `instructions` and all its PEs
    /// `every_pe`, against a tick that holds `budget` instructions.
    pub fn count(&mut self, tick: u32, instructions: u64, every_pe: u64, budget: u64) {
        self.ticks += 1;
        self.total += instructions;
        self.every_pe += every_pe;
        if instructions > self.worst {
            (self.worst, self.worst_tick) = (instructions, tick);
        }
        self.overruns += (instructions > budget) as u32;
    }

    /// In time, at the default `PeClock`, against `tick`.
    pub fn time(&self, tick: Duration) -> s2_proto::service::ChipTime {
        let clock = PeClock::default();
        let us = |instructions: f64| clock.seconds(instructions) * 1e6;
        s2_proto::service::ChipTime {
            clock_mhz: clock.mhz,
            cycles_per_instruction: clock.cycles_per_instruction,
            tick_us: tick.as_secs_f64() * 1e6,
            mean_us: us(self.total as f64 / self.ticks.max(1) as f64),
            worst_us: us(self.worst as f64),
            worst_tick: self.worst_tick,
            overruns: self.overruns,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::image::Recording;

    fn sources(programs: Vec<Program>) -> PeImage {
        PeImage {
            pe: 0,
            neurons: 100,
            steps: 10,
            routing_key: 0,
            body: std::sync::Arc::new(Body::Sources { programs }),
            recording: Recording::default(),
        }
    }

    #[test]
    fn a_one_phase_segment_costs_its_sources_only_their_sends() {
        let one_phase = sources(vec![Program::Periodic(vec![(0, 10, Values::Uniform(5), Values::Uniform(0))])]);
        assert_eq!(OwnTick::of(&one_phase), OwnTick { base: TICK + SEGMENT, per_spike: SOURCE_ONE_PHASE_SPIKE });
        let phases = Values::Each((0..100).map(|i| i % 5).collect());
        let own_phases = sources(vec![Program::Periodic(vec![(0, 10, Values::Uniform(5), phases)])]);
        assert_eq!(
            OwnTick::of(&own_phases),
            OwnTick { base: TICK + SEGMENT + 100 * SOURCE_PERIODIC, per_spike: SOURCE_SPIKE }
        );
        // Any other program on the PE makes its spikes cost what a non-one-phase spike does.
        let mixed = sources(vec![
            Program::Periodic(vec![(0, 10, Values::Uniform(5), Values::Uniform(0))]),
            Program::Stored(vec![3 << 8]),
        ]);
        assert_eq!(OwnTick::of(&mixed).per_spike, SOURCE_SPIKE);
    }

    #[test]
    fn a_packet_searches_the_table_only_when_its_source_pe_changes() {
        let mut last = LastSources::new(2);
        assert_eq!(last.search(0, 7 << 8 | 3), PACKET_SEARCH, "the first packet searches");
        assert_eq!(last.search(0, 7 << 8 | 200), 0, "the same sender's next neuron does not");
        assert_eq!(last.search(1, 7 << 8 | 3), PACKET_SEARCH, "each PE keeps its own");
        assert_eq!(last.search(0, 8 << 8), PACKET_SEARCH, "another sender does");
        assert_eq!(last.search(0, 7 << 8), PACKET_SEARCH, "and the first again after it");
    }
}
