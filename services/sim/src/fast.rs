//! The fast engine: structure-of-arrays state, event-driven fan-out, structured connectors kept
//! structured (all-to-all is one population-wide term minus self), no allocation per step once
//! warm, and per-population loops the compiler vectorises. The arithmetic is `s2_proto::model`'s.

use crate::sources::SourcePopulation;
use crate::{Engine, EngineError, Layout};
use s2_proto::model::{self, Membrane, DELAY_SLOTS};
use s2_proto::{validate, Connector, Job, Limits, Model, Network, Receptor, SourceStimulus};
use std::sync::Arc;

/// Connectivity and parameters of a network: immutable, shared by every copy in a batch.
pub(crate) struct Topology {
    pub layout: Layout,
    populations: Vec<PopulationTopology>,
    /// Outgoing projections of each population.
    outgoing: Vec<Vec<Fanout>>,
}

enum PopulationTopology {
    Neurons(Box<NeuronParams>),
    Sources { size: u32 },
}

struct NeuronParams {
    model: Model,
    size: usize,
    theta: Vec<f32>,
    beta: Vec<f32>,
    bias: Vec<f32>,
    v_reset: Vec<f32>,
    v_init: Vec<f32>,
    refractory: Vec<u32>,
    alpha: [Vec<f32>; 3],
    /// Channels some projection targets; the others keep a zero trace and no ring.
    used: [bool; 3],
}

/// One projection seen from its pre population.
enum Fanout {
    OneToOne {
        post: usize,
        channel: usize,
        weight: i32,
        delay: u32,
    },
    RingShift {
        post: usize,
        channel: usize,
        shift: u32,
        size: u32,
        weight: i32,
        delay: u32,
    },
    /// Added once per spike to a population-wide counter, then corrected for `i → i` if excluded.
    AllToAll {
        post: usize,
        channel: usize,
        weight: i32,
        delay: u32,
        exclude_self: bool,
        post_size: u32,
    },
    /// Compressed sparse rows: the synapses of pre neuron i are `synapses[rows[i]..rows[i + 1]]`.
    List {
        post: usize,
        channel: usize,
        rows: Vec<u32>,
        synapses: Vec<ListSynapse>,
    },
}

#[derive(Clone, Copy)]
struct ListSynapse {
    post: u32,
    weight: i8,
    delay: u8,
}

impl Topology {
    pub fn compile(network: &Network) -> Topology {
        let layout = Layout::of(network);
        let index = |name: &str| layout.names.iter().position(|n| n == name).unwrap();
        let mut populations: Vec<PopulationTopology> = network
            .populations
            .iter()
            .map(|pop| {
                let size = pop.size as usize;
                let p = &pop.params;
                match pop.model {
                    Model::SpikeSource => PopulationTopology::Sources { size: pop.size },
                    model => PopulationTopology::Neurons(Box::new(NeuronParams {
                        model,
                        size,
                        theta: p.theta.expand(size),
                        beta: p.beta.expand(size),
                        bias: p.bias.expand(size),
                        v_reset: p.v_reset.expand(size),
                        v_init: p.v_init.expand(size),
                        refractory: p.refractory.expand(size),
                        alpha: Receptor::ALL.map(|r| p.alpha(r).expand(size)),
                        used: [false; 3],
                    })),
                }
            })
            .collect();
        let mut outgoing: Vec<Vec<Fanout>> = network.populations.iter().map(|_| Vec::new()).collect();
        for proj in &network.projections {
            let (pre, post) = (index(&proj.pre), index(&proj.post));
            let channel = proj.receptor.index();
            if let PopulationTopology::Neurons(params) = &mut populations[post] {
                params.used[channel] = true;
            }
            let (n_pre, n_post) = (layout.size(pre), layout.size(post));
            let fanout = match &proj.connector {
                Connector::OneToOne(w) => Fanout::OneToOne { post, channel, weight: w.weight as i32, delay: w.delay },
                Connector::RingShift(r) => Fanout::RingShift {
                    post,
                    channel,
                    shift: r.offset.rem_euclid(n_post as i64) as u32,
                    size: n_post,
                    weight: r.weight as i32,
                    delay: r.delay,
                },
                Connector::AllToAll(a) => Fanout::AllToAll {
                    post,
                    channel,
                    weight: a.weight as i32,
                    delay: a.delay,
                    exclude_self: !a.allow_self,
                    post_size: n_post,
                },
                Connector::List(list) => {
                    let mut rows = vec![0u32; n_pre as usize + 1];
                    for s in list {
                        rows[s.pre as usize + 1] += 1;
                    }
                    for i in 0..n_pre as usize {
                        rows[i + 1] += rows[i];
                    }
                    let mut fill = rows.clone();
                    let mut synapses = vec![ListSynapse { post: 0, weight: 0, delay: 0 }; list.len()];
                    for s in list {
                        let at = &mut fill[s.pre as usize];
                        synapses[*at as usize] =
                            ListSynapse { post: s.post, weight: s.weight as i8, delay: s.delay as u8 };
                        *at += 1;
                    }
                    Fanout::List { post, channel, rows, synapses }
                }
            };
            outgoing[pre].push(fanout);
        }
        Topology { layout, populations, outgoing }
    }
}

/// Pending input of one channel of a population: an exact integer per neuron and slot, plus a
/// population-wide integer per slot for all-to-all connectors.
struct Ring {
    /// Slot-major: slot `s` of neuron `i` is `pending[s * size + i]`.
    pending: Vec<i32>,
    broadcast: [i32; DELAY_SLOTS],
}

struct NeuronState {
    v: Vec<f32>,
    refractory_left: Vec<u32>,
    traces: [Vec<f32>; 3],
    rings: [Option<Ring>; 3],
    spiked: Vec<u8>,
}

enum PopulationState {
    Neurons(Box<NeuronState>),
    Sources(SourcePopulation),
}

pub struct FastEngine {
    topology: Arc<Topology>,
    populations: Vec<PopulationState>,
    step: u32,
    fired: Vec<u32>,
    /// `fired[fired_from[p]..fired_from[p + 1]]` are population p's spikes of the last step.
    fired_from: Vec<usize>,
    scratch: Vec<u32>,
}

impl FastEngine {
    pub fn new(job: &Job, limits: &Limits) -> Result<Self, EngineError> {
        validate(job, limits)?;
        Ok(Self::with_topology(Arc::new(Topology::compile(&job.network)), &job.stimulus))
    }

    /// A fresh simulation of an already compiled (and validated) network with its own stimulus.
    pub(crate) fn with_topology(topology: Arc<Topology>, stimulus: &[SourceStimulus]) -> Self {
        let populations = topology
            .populations
            .iter()
            .enumerate()
            .map(|(p, pop)| match pop {
                PopulationTopology::Neurons(params) => PopulationState::Neurons(Box::new(NeuronState {
                    v: params.v_init.clone(),
                    refractory_left: vec![0; params.size],
                    traces: std::array::from_fn(|_| vec![0.0; params.size]),
                    rings: std::array::from_fn(|c| {
                        params.used[c]
                            .then(|| Ring { pending: vec![0; params.size * DELAY_SLOTS], broadcast: [0; DELAY_SLOTS] })
                    }),
                    spiked: vec![0; params.size],
                })),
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
            populations,
            step: 0,
            fired: Vec::new(),
            fired_from: vec![0; count + 1],
            scratch: Vec::new(),
        }
    }
}

/// Deliver this step's slot of every channel and decay the traces (steps 1–2 of MODEL.md).
fn deliver(params: &NeuronParams, state: &mut NeuronState, slot: usize) {
    let n = params.size;
    for channel in 0..3 {
        let Some(ring) = &mut state.rings[channel] else { continue };
        let broadcast = std::mem::take(&mut ring.broadcast[slot]);
        let pending = &mut ring.pending[slot * n..(slot + 1) * n];
        let trace = &mut state.traces[channel][..n];
        let alpha = &params.alpha[channel][..n];
        for ((input, s), &a) in pending.iter_mut().zip(trace.iter_mut()).zip(alpha) {
            *s = model::decay_and_add(a, *s, *input + broadcast);
            *input = 0;
        }
    }
}

/// Combine channels and update membranes (steps 3–6 of MODEL.md); marks spikes in `spiked`.
#[inline(always)]
fn integrate(params: &NeuronParams, state: &mut NeuronState, combine: impl Fn(f32, f32, f32) -> f32) {
    let n = params.size;
    let (theta, beta, bias, v_reset, refractory) =
        (&params.theta[..n], &params.beta[..n], &params.bias[..n], &params.v_reset[..n], &params.refractory[..n]);
    let [exc, inh, gain] = &state.traces;
    let (exc, inh, gain) = (&exc[..n], &inh[..n], &gain[..n]);
    let (v, left, spiked) = (&mut state.v[..n], &mut state.refractory_left[..n], &mut state.spiked[..n]);
    for i in 0..n {
        let membrane =
            Membrane { theta: theta[i], beta: beta[i], bias: bias[i], v_reset: v_reset[i], refractory: refractory[i] };
        spiked[i] = model::membrane_step(&membrane, &mut v[i], &mut left[i], combine(exc[i], inh[i], gain[i])) as u8;
    }
}

fn update(params: &NeuronParams, state: &mut NeuronState, slot: usize, base: u32, fired: &mut Vec<u32>) {
    deliver(params, state, slot);
    match params.model {
        Model::Lif => integrate(params, state, |e, i, g| model::combine(Model::Lif, e, i, g)),
        Model::LifGain => integrate(params, state, |e, i, g| model::combine(Model::LifGain, e, i, g)),
        Model::LifGated => integrate(params, state, |e, i, g| model::combine(Model::LifGated, e, i, g)),
        Model::SpikeSource => unreachable!("sources have no membrane"),
    }
    // Spikes are rare: skip 16 neurons at a time while none fired.
    for (c, chunk) in state.spiked.chunks(16).enumerate() {
        if chunk.iter().fold(0u8, |acc, &s| acc | s) != 0 {
            for (k, &s) in chunk.iter().enumerate() {
                if s != 0 {
                    fired.push(base + (c * 16 + k) as u32);
                }
            }
        }
    }
}

fn ring_of(populations: &mut [PopulationState], post: usize, channel: usize) -> (&mut Ring, usize) {
    match &mut populations[post] {
        PopulationState::Neurons(state) => {
            let size = state.v.len();
            (state.rings[channel].as_mut().expect("targeted channels have a ring"), size)
        }
        PopulationState::Sources(_) => unreachable!("validation forbids projections onto sources"),
    }
}

/// Send the spikes of one pre population (local indices) through one projection.
fn fan_out(fanout: &Fanout, spikes: impl Iterator<Item = u32> + Clone, step: u32, populations: &mut [PopulationState]) {
    match *fanout {
        Fanout::OneToOne { post, channel, weight, delay } => {
            let (ring, n) = ring_of(populations, post, channel);
            let row = &mut ring.pending[model::arrival_slot(step, delay) * n..][..n];
            spikes.for_each(|i| row[i as usize] += weight);
        }
        Fanout::RingShift { post, channel, shift, size, weight, delay } => {
            let (ring, n) = ring_of(populations, post, channel);
            let row = &mut ring.pending[model::arrival_slot(step, delay) * n..][..n];
            spikes.for_each(|i| {
                let j = i + shift;
                row[(if j >= size { j - size } else { j }) as usize] += weight;
            });
        }
        Fanout::AllToAll { post, channel, weight, delay, exclude_self, post_size } => {
            let (ring, n) = ring_of(populations, post, channel);
            let slot = model::arrival_slot(step, delay);
            ring.broadcast[slot] += weight * spikes.clone().count() as i32;
            if exclude_self {
                let row = &mut ring.pending[slot * n..][..n];
                spikes.filter(|&i| i < post_size).for_each(|i| row[i as usize] -= weight);
            }
        }
        Fanout::List { post, channel, ref rows, ref synapses } => {
            let (ring, n) = ring_of(populations, post, channel);
            for i in spikes {
                for s in &synapses[rows[i as usize] as usize..rows[i as usize + 1] as usize] {
                    ring.pending[model::arrival_slot(step, s.delay as u32) * n + s.post as usize] += s.weight as i32;
                }
            }
        }
    }
}

impl Engine for FastEngine {
    fn name(&self) -> &'static str {
        "fast"
    }

    fn step(&mut self) {
        let step = self.step;
        let slot = model::current_slot(step);
        let topology = &*self.topology;
        self.fired.clear();
        for (p, (pop, state)) in topology.populations.iter().zip(&mut self.populations).enumerate() {
            self.fired_from[p] = self.fired.len();
            let base = topology.layout.offsets[p];
            match (pop, state) {
                (PopulationTopology::Neurons(params), PopulationState::Neurons(state)) => {
                    update(params, state, slot, base, &mut self.fired)
                }
                (PopulationTopology::Sources { .. }, PopulationState::Sources(sources)) => {
                    self.scratch.clear();
                    sources.fire(step, &mut self.scratch);
                    self.fired.extend(self.scratch.iter().map(|&i| base + i));
                }
                _ => unreachable!("state is built from the topology"),
            }
        }
        self.fired_from[topology.populations.len()] = self.fired.len();
        for (p, fanouts) in topology.outgoing.iter().enumerate() {
            let (from, to) = (self.fired_from[p], self.fired_from[p + 1]);
            if from == to {
                continue;
            }
            let base = topology.layout.offsets[p];
            let spikes = self.fired[from..to].iter().map(|&g| g - base);
            for fanout in fanouts {
                fan_out(fanout, spikes.clone(), step, &mut self.populations);
            }
        }
        self.step += 1;
    }

    fn fired(&self) -> &[u32] {
        &self.fired
    }

    fn voltage(&self, population: usize, neuron: u32) -> f32 {
        match &self.populations[population] {
            PopulationState::Neurons(state) => state.v[neuron as usize],
            PopulationState::Sources(_) => f32::NAN,
        }
    }
}
