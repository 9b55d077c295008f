//! The fast engine: neurons in blocks of eight lanes (`block.rs`, `lanes.rs`), event-driven fan-out,
//! structured connectors kept structured (all-to-all, and one-to-one or ring-shift from a
//! population whose every neuron fired, are one population-wide term), no allocation per step
//! once warm. In populations of more than [`UNTRACKED_BLOCKS`] blocks each block is classed by
//! what its next step may skip ([`Class`]), and the neurons that have had only population-wide
//! input share one common state ([`Common`]). A network of at most 16 blocks of neurons runs
//! the whole-network loop of `whole.rs` instead, with no work per population or projection.
//! The arithmetic is `s2_proto::model`'s, over [`Lanes`].
//!
//! Here: the engine, its fan-out of spikes and its live inputs. `topology.rs` compiles the
//! network, `classes.rs` keeps what is known of each block, `integrate.rs` steps a population.

use crate::block::{drive, lanes, ring_slots, take_all, trace, update_block, Block, Padded};
use crate::lanes::{Simd, C8, F8, I8, M8, WIDTH};
use crate::sources::SourcePopulation;
use crate::whole::{Span, WholeState, Wiring};
use crate::{Engine, Layout};
use s2_proto::model::{self, Adaptation, AlphaShape, Conductance, Izhikevich, Lanes, Membrane, DELAY_SLOTS};
use s2_proto::{Connector, CurrentInjection, Model, Network, Receptor, SourceStimulus, ValidJob};
use std::sync::Arc;

mod classes;
mod currents;
mod integrate;
mod topology;

use classes::*;
use integrate::*;
pub(crate) use topology::Topology;
use topology::*;

enum PopulationState {
    Neurons(Box<NeuronState>),
    Sources(SourcePopulation),
    /// A neuron population of a network the whole-network loop runs: its state is the loop's.
    Whole,
}

/// The fast engine: event-driven and structure-of-arrays, with structured connectors kept
/// structured; bit-exact with the reference engine.
pub struct FastEngine {
    topology: Arc<Topology>,
    simd: Simd,
    populations: Vec<PopulationState>,
    /// The state of the whole-network loop, where it runs the network's neurons.
    whole: Option<WholeState>,
    step: u32,
    fired: Vec<u32>,
    /// `fired[fired_from[p]..fired_from[p + 1]]` are population p's spikes of the last step.
    fired_from: Vec<usize>,
}

impl FastEngine {
    /// A fresh simulation of `job`.
    pub fn new(job: &ValidJob) -> Self {
        Self::with_topology(Arc::new(Topology::compile(&job.network, &job.currents)), &job.stimulus)
    }

    /// A fresh simulation of an already compiled (and validated) network with its own stimulus.
    pub(crate) fn with_topology(topology: Arc<Topology>, stimulus: &[SourceStimulus]) -> Self {
        Self::build(topology, stimulus, true, UNTRACKED_BLOCKS)
    }

    /// A fresh simulation: by the whole-network loop if `whole` allows and the network is small
    /// enough, else by population, tracking those of more than `untracked_blocks` blocks.
    fn build(topology: Arc<Topology>, stimulus: &[SourceStimulus], whole: bool, untracked_blocks: usize) -> Self {
        let whole = topology.whole.as_ref().filter(|_| whole).map(WholeState::new);
        let populations = topology
            .populations
            .iter()
            .enumerate()
            .map(|(p, pop)| match pop {
                PopulationTopology::Neurons(_) if whole.is_some() => PopulationState::Whole,
                PopulationTopology::Neurons(params) => {
                    let mut state = NeuronState::new(params, untracked_blocks);
                    if !topology.currents[p].is_empty() {
                        state.driven = Some(Box::new(currents::Driven::new(params)));
                    }
                    PopulationState::Neurons(Box::new(state))
                }
                PopulationTopology::Sources { size } => {
                    let name = &topology.layout.names[p];
                    let generators: Vec<_> = stimulus
                        .iter()
                        .filter(|s| &s.population == name)
                        .flat_map(|s| s.generators.iter().cloned())
                        .collect();
                    PopulationState::Sources(SourcePopulation::new(*size, &generators))
                }
            })
            .collect();
        let count = topology.populations.len();
        FastEngine {
            topology,
            simd: Simd::detect(),
            populations,
            whole,
            step: 0,
            fired: Vec::new(),
            fired_from: vec![0; count + 1],
        }
    }
}

/// Blocks of `WIDTH` neurons of a population of `size` (the last one padded).
fn blocks(size: usize) -> usize {
    size.div_ceil(WIDTH).max(1)
}

/// The ring of one channel of a population, its number of blocks, and where fan-out records
/// which blocks have input of their own due at which step.
fn ring_of(populations: &mut [PopulationState], post: usize, channel: usize) -> (&mut Ring, usize, Marks<'_>) {
    match &mut populations[post] {
        PopulationState::Neurons(state) => {
            let blocks = state.blocks.len();
            let NeuronState { rings, due, due_bits, tracked, .. } = &mut **state;
            let marks = Marks { due, due_bits, tracked: *tracked };
            (rings[channel].as_mut().expect("targeted channels have a ring"), blocks, marks)
        }
        PopulationState::Sources(_) => unreachable!("validation forbids projections onto sources"),
        PopulationState::Whole => unreachable!("the whole-network loop sends its own spikes"),
    }
}

/// Where fan-out records that a block has input of its own due.
struct Marks<'a> {
    due: &'a mut [Vec<u32>; DELAY_SLOTS],
    due_bits: &'a mut [u8],
    /// Untracked populations update every block anyway.
    tracked: bool,
}

impl Marks<'_> {
    /// Neuron `neuron` has input of its own due at the step of ring slot `arrival` (modulo 8).
    fn mark(&mut self, neuron: usize, arrival: usize) {
        let block = neuron / WIDTH;
        if self.tracked && self.due_bits[block] & (1 << arrival) == 0 {
            self.due_bits[block] |= 1 << arrival;
            self.due[arrival].push(block as u32);
        }
    }
}

#[cfg(test)]
impl FastEngine {
    /// Run the portable build of the neuron loop, to check it against the wider builds.
    pub(crate) fn use_baseline_simd(&mut self) {
        self.simd = Simd::Baseline;
    }

    /// A fresh simulation of `job` that tracks every population, however small, to check the
    /// tracked loop on the random jobs' small populations.
    pub(crate) fn tracking_every_population(job: &ValidJob) -> Self {
        Self::build(Arc::new(Topology::compile(&job.network, &job.currents)), &job.stimulus, false, 0)
    }

    /// A fresh simulation of `job` by the population loop, however small the network.
    pub(crate) fn by_population(job: &ValidJob) -> Self {
        Self::build(Arc::new(Topology::compile(&job.network, &job.currents)), &job.stimulus, false, UNTRACKED_BLOCKS)
    }

    /// Whether the whole-network loop runs this simulation.
    pub(crate) fn runs_whole_network(&self) -> bool {
        self.whole.is_some()
    }
}

/// Send the spikes of one pre population (local indices) through one projection. Where `every`
/// neuron of the pre population fired, a one-to-one or ring-shift projection gives every post
/// neuron `weight` (and an all-to-all one `weight` times the count, less its own where excluded):
/// a population-wide term, added once (exact, integer sums).
fn fan_out(
    fanout: &Fanout,
    spikes: impl Iterator<Item = u32> + Clone,
    every: bool,
    step: u32,
    populations: &mut [PopulationState],
) {
    let due = |delay: u32| model::arrival_slot(step, delay);
    match *fanout {
        Fanout::OneToOne { post, channel, weight, delay } | Fanout::RingShift { post, channel, weight, delay, .. }
            if every =>
        {
            let (ring, _, _) = ring_of(populations, post, channel);
            let slot = ring.arrival(step, delay);
            ring.broadcast[slot] += weight;
        }
        Fanout::OneToOne { post, channel, weight, delay } => {
            let (ring, blocks, mut marks) = ring_of(populations, post, channel);
            let slot = ring.arrival(step, delay);
            spikes.for_each(|i| {
                ring.add(slot, blocks, i as usize, weight);
                marks.mark(i as usize, due(delay));
            });
        }
        Fanout::RingShift { post, channel, shift, size, weight, delay } => {
            let (ring, blocks, mut marks) = ring_of(populations, post, channel);
            let slot = ring.arrival(step, delay);
            spikes.for_each(|i| {
                let j = i + shift;
                let target = (if j >= size { j - size } else { j }) as usize;
                ring.add(slot, blocks, target, weight);
                marks.mark(target, due(delay));
            });
        }
        Fanout::AllToAll { post, channel, weight, delay, exclude_self, post_size } => {
            let (ring, blocks, mut marks) = ring_of(populations, post, channel);
            let slot = ring.arrival(step, delay);
            let count = spikes.clone().count() as i32;
            if every && exclude_self && count as u32 == post_size {
                ring.broadcast[slot] += weight * (count - 1);
                return;
            }
            ring.broadcast[slot] += weight * count;
            if exclude_self {
                spikes.filter(|&i| i < post_size).for_each(|i| {
                    ring.add(slot, blocks, i as usize, -weight);
                    marks.mark(i as usize, due(delay));
                });
            }
        }
        Fanout::List { post, channel, ref rows, ref synapses } => {
            let (ring, blocks, mut marks) = ring_of(populations, post, channel);
            for i in spikes {
                for &s in &synapses[rows[i as usize] as usize..rows[i as usize + 1] as usize] {
                    let slot = ring.arrival(step, s.delay());
                    ring.add(slot, blocks, s.post as usize, s.weight());
                    marks.mark(s.post as usize, due(s.delay()));
                }
            }
        }
    }
}

/// Why a live input was not applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LiveError {
    /// The input is for a step that has already run.
    #[error("input for step {step} arrived when step {next} was next: too late")]
    Late {
        /// The step the input was for.
        step: u32,
        /// The step the engine runs next.
        next: u32,
    },
    /// The named population does not exist or is not a spike source.
    #[error("population {0:?} is not a spike source of this network")]
    NotASource(String),
    /// The named engine does not take live inputs.
    #[error("the {0} engine takes no live inputs")]
    Unsupported(&'static str),
}

impl FastEngine {
    /// The step the next [`Engine::step`] runs.
    pub fn next_step(&self) -> u32 {
        self.step
    }

    /// One step of the population loop: each population, then each projection.
    fn step_by_population(&mut self) {
        let step = self.step;
        let topology = &*self.topology;
        let (fired, fired_from, populations) = (&mut self.fired, &mut self.fired_from, &mut self.populations);
        fired.clear();
        // All populations in one entry to the vector build: entering it costs more than a
        // small population's update.
        self.simd.run(
            #[inline(always)]
            || {
                for (p, (pop, state)) in topology.populations.iter().zip(populations.iter_mut()).enumerate() {
                    fired_from[p] = fired.len();
                    let base = topology.layout.offsets[p];
                    match (pop, state) {
                        (PopulationTopology::Neurons(params), PopulationState::Neurons(state)) => {
                            // A population with currents runs on its copy of the parameters,
                            // with this step's biases (one call: the loop is inlined there).
                            let mut driven = state.driven.take();
                            if let Some(driven) = driven.as_mut() {
                                driven.at(step, &topology.currents[p]);
                            }
                            let own = driven.as_ref().map_or(&**params, |d| &d.params);
                            let spiked = integrate_model(own, state, step);
                            state.driven = driven;
                            if spiked {
                                collect_spikes(state, params.size, base, fired);
                            }
                        }
                        (PopulationTopology::Sources { .. }, PopulationState::Sources(sources)) => {
                            sources.fire(step, base, fired);
                        }
                        _ => unreachable!("state is built from the topology"),
                    }
                }
            },
        );
        self.fired_from[topology.populations.len()] = self.fired.len();
        for (p, fanouts) in topology.outgoing.iter().enumerate() {
            let (from, to) = (self.fired_from[p], self.fired_from[p + 1]);
            if from == to {
                continue;
            }
            let base = topology.layout.offsets[p];
            let spikes = self.fired[from..to].iter().map(|&g| g - base);
            let every = (to - from) as u32 == topology.layout.size(p);
            for fanout in fanouts {
                fan_out(fanout, spikes.clone(), every, step, &mut self.populations);
            }
        }
    }

    /// One step of the whole-network loop: every neuron, the spikes in order, then every spike.
    fn step_whole(&mut self) {
        let FastEngine { topology, simd, populations, whole, step, fired, .. } = self;
        let wiring = topology.whole.as_ref().expect("the whole-network loop runs only with its wiring");
        let state = whole.as_mut().expect("the whole-network loop runs this network");
        fired.clear();
        let any = state.update(wiring, *step, *simd);
        for span in wiring.spans() {
            match *span {
                Span::Neurons { first, size, base } => {
                    if any {
                        state.spikes(first, size, base, fired);
                    }
                }
                Span::Sources { population, base } => {
                    let PopulationState::Sources(sources) = &mut populations[population] else {
                        unreachable!("spans name sources by their population")
                    };
                    sources.fire(*step, base, fired);
                }
            }
        }
        state.fan_out(wiring, fired, *step);
    }

    /// Apply a live input (MODEL.md, "Live inputs") for a step that has not run yet. The input
    /// must be valid for the network (`s2_proto::live::check`).
    fn apply_input(&mut self, applied: &s2_proto::live::Applied) -> Result<(), LiveError> {
        use s2_proto::live::{EngineInput, Inject, SetGenerators};
        if applied.step < self.step {
            return Err(LiveError::Late { step: applied.step, next: self.step });
        }
        let name = applied.input.population();
        let index = self.topology.layout.names.iter().position(|n| n == name);
        let Some(PopulationState::Sources(sources)) = index.map(|p| &mut self.populations[p]) else {
            return Err(LiveError::NotASource(name.to_string()));
        };
        match &applied.input {
            EngineInput::Inject(Inject { neurons, .. }) => sources.inject(applied.step, neurons),
            EngineInput::SetGenerators(SetGenerators { generators, .. }) => {
                sources.set_generators(applied.step, generators);
            }
        }
        Ok(())
    }
}

impl Engine for FastEngine {
    fn name(&self) -> &'static str {
        "fast"
    }

    fn step(&mut self) {
        if self.whole.is_some() {
            self.step_whole();
        } else {
            self.step_by_population();
        }
        self.step += 1;
    }

    fn fired(&self) -> &[u32] {
        &self.fired
    }

    fn voltage(&self, population: usize, neuron: u32) -> f32 {
        match (&self.topology.populations[population], &self.populations[population]) {
            (PopulationTopology::Neurons(params), PopulationState::Neurons(state)) => {
                state.voltage(params, neuron as usize, self.step.wrapping_sub(1))
            }
            (_, PopulationState::Sources(_)) => f32::NAN,
            (_, PopulationState::Whole) => {
                let state = self.whole.as_ref().expect("the whole-network loop runs this network");
                let wiring = self.topology.whole.as_ref().expect("the whole-network loop runs only with its wiring");
                state.voltage(wiring.first(population).expect("neuron populations are in the array") + neuron as usize)
            }
            (PopulationTopology::Sources { .. }, PopulationState::Neurons(_)) => {
                unreachable!("state is built from the topology")
            }
        }
    }

    fn apply(&mut self, input: &s2_proto::live::Applied) -> Result<(), LiveError> {
        self.apply_input(input)
    }
}
