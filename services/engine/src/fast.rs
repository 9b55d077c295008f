//! The fast engine: structure-of-arrays state, event-driven fan-out, structured connectors kept
//! structured (all-to-all is one population-wide term minus self), no allocation per step once
//! warm, and per-population loops the compiler vectorises. The arithmetic is `s2_proto::model`'s.

use crate::sources::SourcePopulation;
use crate::{Engine, Layout};
use s2_proto::model::{self, Membrane, DELAY_SLOTS};
use s2_proto::{Connector, Model, Network, Receptor, SourceStimulus, ValidJob};
use std::sync::Arc;

/// Connectivity and parameters of a network: immutable, shared by every copy in a batch.
pub(crate) struct Topology {
    pub layout: Layout,
    populations: Vec<PopulationTopology>,
    /// Outgoing projections of each population.
    outgoing: Vec<Vec<Fanout>>,
}

/// Which build of the neuron loop runs. The wider builds do the same IEEE operations in the same
/// order in wider registers (no FMA is enabled), so every build gives identical bits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Simd {
    Baseline,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Simd {
    fn detect() -> Simd {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f")
                && std::is_x86_feature_detected!("avx512bw")
                && std::is_x86_feature_detected!("avx512vl")
            {
                return Simd::Avx512;
            }
            if std::is_x86_feature_detected!("avx2") {
                return Simd::Avx2;
            }
        }
        Simd::Baseline
    }
}

enum PopulationTopology {
    Neurons(Box<NeuronParams>),
    Sources { size: u32 },
}

/// Per-neuron parameter arrays; when every neuron of the population shares every value
/// (`uniform`), each array holds one entry, which the loop keeps in a register.
struct NeuronParams {
    model: Model,
    size: usize,
    uniform: bool,
    theta: Vec<f32>,
    beta: Vec<f32>,
    bias: Vec<f32>,
    v_reset: Vec<f32>,
    v_init: Vec<f32>,
    refractory: Vec<u32>,
    alpha: [Vec<f32>; 3],
    /// Largest delay of the projections onto each channel.
    max_delay: [u32; 3],
    /// Per block: every neuron has bias 0, so a neuron at rest with no input stays at rest.
    can_rest: Vec<bool>,
}

impl NeuronParams {
    fn new(model: Model, size: usize, p: &s2_proto::Params) -> Self {
        let mut params = NeuronParams {
            model,
            size,
            uniform: false,
            theta: p.theta.expand(size),
            beta: p.beta.expand(size),
            bias: p.bias.expand(size),
            v_reset: p.v_reset.expand(size),
            v_init: p.v_init.expand(size),
            refractory: p.refractory.expand(size),
            alpha: Receptor::ALL.map(|r| p.alpha(r).expand(size)),
            max_delay: [0; 3],
            can_rest: Vec::new(),
        };
        // Padding neurons of a non-uniform population never reach their threshold.
        let full = padded(size);
        params.theta.resize(full, f32::INFINITY);
        for v in [&mut params.beta, &mut params.bias, &mut params.v_reset, &mut params.v_init] {
            v.resize(full, 0.0);
        }
        params.alpha.iter_mut().for_each(|v| v.resize(full, 0.0));
        params.refractory.resize(full, 0);
        params.can_rest = params.bias.chunks(LANES).map(|block| block.iter().all(|&b| b == 0.0)).collect();
        let same = |values: &[f32]| values[..size].windows(2).all(|w| w[0].to_bits() == w[1].to_bits());
        let floats = [&params.theta, &params.beta, &params.bias, &params.v_reset];
        params.uniform = floats.iter().chain(&params.alpha.each_ref()).all(|v| same(v))
            && params.refractory[..size].windows(2).all(|w| w[0] == w[1]);
        if params.uniform {
            for v in [&mut params.theta, &mut params.beta, &mut params.bias, &mut params.v_reset] {
                v.truncate(1);
            }
            params.alpha.iter_mut().for_each(|v| v.truncate(1));
            params.refractory.truncate(1);
        }
        params
    }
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
    pub(crate) fn compile(network: &Network) -> Topology {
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
                    model => PopulationTopology::Neurons(Box::new(NeuronParams::new(model, size, p))),
                }
            })
            .collect();
        let mut outgoing: Vec<Vec<Fanout>> = network.populations.iter().map(|_| Vec::new()).collect();
        for proj in &network.projections {
            let (pre, post) = (index(&proj.pre), index(&proj.post));
            let channel = proj.receptor.index();
            if let PopulationTopology::Neurons(params) = &mut populations[post] {
                let delays = match &proj.connector {
                    Connector::OneToOne(w) => w.delay,
                    Connector::RingShift(r) => r.delay,
                    Connector::AllToAll(a) => a.delay,
                    Connector::List(list) => list.iter().map(|s| s.delay).max().unwrap_or(0),
                };
                params.max_delay[channel] = params.max_delay[channel].max(delays);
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
///
/// MODEL.md's ring has 8 slots; a channel whose projections have delays of at most `d` needs only
/// the next power of two ≥ d + 1 of them (step t's slot is emptied before step t's spikes land,
/// so a 0-delay channel needs one). Fewer slots keep the ring in L1 cache.
struct Ring {
    /// Slot-major: slot `s` of neuron `i` is `pending[s * size + i]`.
    pending: Vec<i32>,
    broadcast: [i32; DELAY_SLOTS],
    /// Number of slots minus one.
    mask: usize,
}

impl Ring {
    fn new(size: usize, max_delay: u32) -> Ring {
        let slots = (max_delay as usize + 1).next_power_of_two();
        Ring { pending: vec![0; size * slots], broadcast: [0; DELAY_SLOTS], mask: slots - 1 }
    }

    /// Slot consumed at `step` (MODEL.md's `t mod 8`, folded onto this ring).
    fn current(&self, step: u32) -> usize {
        model::current_slot(step) & self.mask
    }

    /// Slot a spike of `step` with `delay` lands in.
    fn arrival(&self, step: u32, delay: u32) -> usize {
        model::arrival_slot(step, delay) & self.mask
    }
}

struct NeuronState {
    v: Vec<f32>,
    refractory_left: Vec<u32>,
    traces: [Vec<f32>; 3],
    /// A ring for each channel of the model; `None` for channels the model lacks.
    rings: [Option<Ring>; 3],
    /// Per neuron: 1 if it spiked at the last step (a word per neuron: the loop stores its
    /// comparison results without packing them).
    spiked: Vec<u32>,
    /// Per block of `LANES` neurons: every neuron was at rest after its last update (V, the
    /// excitatory and inhibitory traces and the refractory counter all exactly 0, no spike).
    at_rest: Vec<bool>,
    /// Per block: the last step at which excitatory or inhibitory input is due.
    input_until: Vec<u32>,
    /// The last step at which population-wide (all-to-all) excitatory or inhibitory input is due.
    broadcast_until: u32,
}

enum PopulationState {
    Neurons(Box<NeuronState>),
    Sources(SourcePopulation),
}

/// The fast engine: event-driven and structure-of-arrays, with structured connectors kept
/// structured; bit-exact with the reference engine.
pub struct FastEngine {
    topology: Arc<Topology>,
    simd: Simd,
    populations: Vec<PopulationState>,
    step: u32,
    fired: Vec<u32>,
    /// `fired[fired_from[p]..fired_from[p + 1]]` are population p's spikes of the last step.
    fired_from: Vec<usize>,
    scratch: Vec<u32>,
}

impl FastEngine {
    /// A fresh simulation of `job`.
    pub fn new(job: &ValidJob) -> Self {
        Self::with_topology(Arc::new(Topology::compile(&job.network)), &job.stimulus)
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
                    refractory_left: vec![0; padded(params.size)],
                    traces: std::array::from_fn(|_| vec![0.0; padded(params.size)]),
                    rings: Receptor::ALL.map(|r| {
                        params
                            .model
                            .receptors()
                            .contains(&r)
                            .then(|| Ring::new(padded(params.size), params.max_delay[r.index()]))
                    }),
                    spiked: vec![0; padded(params.size)],
                    at_rest: vec![false; blocks(params.size)],
                    input_until: vec![0; blocks(params.size)],
                    broadcast_until: 0,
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
            simd: Simd::detect(),
            populations,
            step: 0,
            fired: Vec::new(),
            fired_from: vec![0; count + 1],
            scratch: Vec::new(),
        }
    }
}

/// Per-neuron arrays of all but small populations hold a whole number of these blocks, and the
/// neuron loop runs one block at a time: with a trip count the compiler knows, it vectorises the
/// whole block with no scalar remainder, and the block's rest flag is a reduction in registers.
const LANES: usize = 64;

/// Populations up to this size are cheaper as a short scalar loop than as one 64-neuron pass,
/// so they get no padding.
const SMALL: usize = 16;

/// Blocks of `LANES` neurons of a population of `size` (one, possibly partial, when it is small).
fn blocks(size: usize) -> usize {
    padded(size).div_ceil(LANES)
}

fn padded(size: usize) -> usize {
    if size <= SMALL {
        size
    } else {
        size.div_ceil(LANES) * LANES
    }
}

/// The slices of one channel for the current step.
struct Channel<'a> {
    pending: &'a mut [i32],
    broadcast: i32,
    trace: &'a mut [f32],
    alpha: &'a [f32],
}

fn channel<'a>(trace: &'a mut [f32], ring: &'a mut Option<Ring>, alpha: &'a [f32], step: u32) -> Channel<'a> {
    match ring {
        Some(ring) => {
            let n = trace.len();
            let slot = ring.current(step);
            Channel {
                pending: &mut ring.pending[slot * n..][..n],
                broadcast: std::mem::take(&mut ring.broadcast[slot]),
                trace,
                alpha,
            }
        }
        None => Channel { pending: &mut [], broadcast: 0, trace: &mut [], alpha: &[] },
    }
}

impl Channel<'_> {
    /// The neurons `range` of this channel (parameters: all of them, or the one uniform value).
    #[inline(always)]
    fn part<const USED: bool, const UNIFORM: bool>(&mut self, range: std::ops::Range<usize>) -> Channel<'_> {
        if !USED {
            return Channel { pending: &mut [], broadcast: 0, trace: &mut [], alpha: &[] };
        }
        Channel {
            pending: &mut self.pending[range.clone()],
            broadcast: self.broadcast,
            trace: &mut self.trace[range.clone()],
            alpha: if UNIFORM { &self.alpha[..1] } else { &self.alpha[range] },
        }
    }

    /// Steps 1–2 of MODEL.md for neuron `i`: take the slot's exact input, decay, add.
    #[inline(always)]
    fn deliver<const UNIFORM: bool>(&mut self, i: usize) -> f32 {
        let input = self.pending[i] + self.broadcast;
        self.pending[i] = 0;
        let alpha = if UNIFORM { self.alpha[0] } else { self.alpha[i] };
        self.trace[i] = model::decay_and_add(alpha, self.trace[i], input);
        self.trace[i]
    }
}

/// What one pass of the neuron loop saw.
struct Pass {
    /// Some neuron spiked.
    fired: bool,
    /// Some neuron is not at rest after its update (V, exc, inh, counter or spike non-zero).
    stirred: bool,
}

/// MODEL.md's steps 1–6 for the neurons `range`, in one pass. `EXC`, `INH`, `GAIN` say which
/// channels the model has; the loop is compiled once per model and per uniform/per-neuron
/// parameters.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn integrate_range<const EXC: bool, const INH: bool, const GAIN: bool, const UNIFORM: bool>(
    model: Model,
    params: &NeuronParams,
    channels: &mut [Channel; 3],
    v: &mut [f32],
    left: &mut [u32],
    spiked: &mut [u32],
    range: std::ops::Range<usize>,
) -> Pass {
    let [exc, inh, gain] = channels;
    let (mut exc, mut inh, mut gain) = (
        exc.part::<EXC, UNIFORM>(range.clone()),
        inh.part::<INH, UNIFORM>(range.clone()),
        gain.part::<GAIN, UNIFORM>(range.clone()),
    );
    let n = range.len();
    let part = if UNIFORM { 0..1 } else { range.clone() };
    let (theta, beta, bias) = (&params.theta[part.clone()], &params.beta[part.clone()], &params.bias[part.clone()]);
    let (v_reset, refractory) = (&params.v_reset[part.clone()], &params.refractory[part]);
    let (v, left, spiked) = (&mut v[range.clone()], &mut left[range.clone()], &mut spiked[range]);
    let (mut fired_any, mut stirred) = (0u32, 0u32);
    for i in 0..n {
        let e = if EXC { exc.deliver::<UNIFORM>(i) } else { 0.0 };
        let h = if INH { inh.deliver::<UNIFORM>(i) } else { 0.0 };
        let g = if GAIN { gain.deliver::<UNIFORM>(i) } else { 0.0 };
        let j = if UNIFORM { 0 } else { i };
        let membrane =
            Membrane { theta: theta[j], beta: beta[j], bias: bias[j], v_reset: v_reset[j], refractory: refractory[j] };
        // Through locals: on `&mut v[i]` the compiler turns "V held while refractory" into a
        // conditional store, a masked store once vectorised, which is slow on x86 (measured: it
        // took 40 % of the loop).
        let (mut vi, mut li) = (v[i], left[i]);
        let fired = model::membrane_step(&membrane, &mut vi, &mut li, model::combine(model, e, h, g)) as u32;
        (v[i], left[i], spiked[i]) = (vi, li, fired);
        fired_any |= fired;
        stirred |= vi.to_bits() | e.to_bits() | h.to_bits() | li | fired;
    }
    Pass { fired: fired_any != 0, stirred: stirred != 0 }
}

/// Step 2 of MODEL.md for the gain channel alone, for the neurons `range`.
#[inline(always)]
fn gain_only<const UNIFORM: bool>(gain: &mut Channel, range: std::ops::Range<usize>) {
    let gain = gain.part::<true, UNIFORM>(range);
    let (pending, trace, broadcast) = (gain.pending, gain.trace, gain.broadcast);
    if UNIFORM {
        let alpha = gain.alpha[0];
        for (input, s) in pending.iter_mut().zip(trace.iter_mut()) {
            *s = model::decay_and_add(alpha, *s, *input + broadcast);
            *input = 0;
        }
    } else {
        for ((input, s), &alpha) in pending.iter_mut().zip(trace.iter_mut()).zip(gain.alpha) {
            *s = model::decay_and_add(alpha, *s, *input + broadcast);
            *input = 0;
        }
    }
}

/// One step of a neuron population, block by block. Blocks whose neurons are all at rest, with
/// no excitatory or inhibitory input due, keep V, the traces and the counter exactly as they are
/// (MODEL.md gives 0 again: 0·alpha + 0, drive 0·gain − 0, (beta·0 + 0) + 0 with bias 0), so only
/// their gain traces, which modulatory input keeps moving, are updated. Everything else gets the
/// full step. Returns whether any neuron spiked.
#[inline(always)]
fn integrate<const EXC: bool, const INH: bool, const GAIN: bool, const UNIFORM: bool>(
    model: Model,
    params: &NeuronParams,
    state: &mut NeuronState,
    step: u32,
) -> bool {
    let NeuronState { v, refractory_left, traces, rings, spiked, at_rest, input_until, broadcast_until } = state;
    let n = v.len();
    let [t_exc, t_inh, t_gain] = traces;
    let [r_exc, r_inh, r_gain] = rings;
    let [a_exc, a_inh, a_gain] = &params.alpha;
    let mut channels =
        [channel(t_exc, r_exc, a_exc, step), channel(t_inh, r_inh, a_inh, step), channel(t_gain, r_gain, a_gain, step)];
    if n <= SMALL {
        // Unpadded and one block: the bookkeeping would cost more than it saves.
        let pass =
            integrate_range::<EXC, INH, GAIN, UNIFORM>(model, params, &mut channels, v, refractory_left, spiked, 0..n);
        return pass.fired;
    }
    let quiet_input = step > *broadcast_until;
    let mut any = false;
    for (b, rest) in at_rest.iter_mut().enumerate() {
        let block = b * LANES..(b + 1) * LANES;
        if *rest && params.can_rest[b] && step > input_until[b] && quiet_input {
            if GAIN {
                gain_only::<UNIFORM>(&mut channels[2], block);
            }
        } else {
            let pass = integrate_range::<EXC, INH, GAIN, UNIFORM>(
                model,
                params,
                &mut channels,
                v,
                refractory_left,
                spiked,
                block,
            );
            any |= pass.fired;
            // A block at rest did not spike at its last update, so its flags stay 0 while it rests.
            *rest = !pass.stirred;
        }
    }
    any
}

/// Dispatch on the model so that each gets its own loop.
#[inline(always)]
fn integrate_model(params: &NeuronParams, state: &mut NeuronState, step: u32) -> bool {
    match (params.model, params.uniform) {
        (Model::Lif, false) => integrate::<true, true, false, false>(Model::Lif, params, state, step),
        (Model::Lif, true) => integrate::<true, true, false, true>(Model::Lif, params, state, step),
        (Model::LifGain, false) => integrate::<true, false, true, false>(Model::LifGain, params, state, step),
        (Model::LifGain, true) => integrate::<true, false, true, true>(Model::LifGain, params, state, step),
        (Model::LifGated, false) => integrate::<true, true, true, false>(Model::LifGated, params, state, step),
        (Model::LifGated, true) => integrate::<true, true, true, true>(Model::LifGated, params, state, step),
        (Model::SpikeSource, _) => unreachable!("sources have no membrane"),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn integrate_avx2(params: &NeuronParams, state: &mut NeuronState, step: u32) -> bool {
    integrate_model(params, state, step)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx512vl")]
fn integrate_avx512(params: &NeuronParams, state: &mut NeuronState, step: u32) -> bool {
    integrate_model(params, state, step)
}

fn update(params: &NeuronParams, state: &mut NeuronState, step: u32, simd: Simd, base: u32, fired: &mut Vec<u32>) {
    let any = match simd {
        Simd::Baseline => integrate_model(params, state, step),
        // SAFETY: `Simd::detect` chose these only where the CPU reported the features.
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2 => unsafe { integrate_avx2(params, state, step) },
        #[cfg(target_arch = "x86_64")]
        Simd::Avx512 => unsafe { integrate_avx512(params, state, step) },
    };
    if any {
        // Padding neurons of a uniform population may spike; they are not part of the network.
        collect_spikes(&state.spiked[..params.size], base, fired);
    }
}

/// Append `base + i` for every `spiked[i] != 0`, in order. Spikes are rare, so 8 flags are tested
/// at a time.
fn collect_spikes(spiked: &[u32], base: u32, fired: &mut Vec<u32>) {
    for (c, chunk) in spiked.chunks(8).enumerate() {
        if chunk.iter().fold(0, |acc, &s| acc | s) != 0 {
            let at = base + 8 * c as u32;
            fired.extend(chunk.iter().enumerate().filter(|(_, &s)| s != 0).map(|(i, _)| at + i as u32));
        }
    }
}

/// The ring of one channel of a population, its padded size, and (for the excitatory and
/// inhibitory channels, which wake resting blocks) the population's input marks.
fn ring_of(populations: &mut [PopulationState], post: usize, channel: usize) -> (&mut Ring, usize, Option<Marks<'_>>) {
    match &mut populations[post] {
        PopulationState::Neurons(state) => {
            let size = state.v.len();
            let NeuronState { rings, input_until, broadcast_until, .. } = &mut **state;
            let marks = (channel != Receptor::Gain.index()).then_some(Marks { input_until, broadcast_until });
            (rings[channel].as_mut().expect("targeted channels have a ring"), size, marks)
        }
        PopulationState::Sources(_) => unreachable!("validation forbids projections onto sources"),
    }
}

/// Where fan-out records that excitatory or inhibitory input is due.
struct Marks<'a> {
    input_until: &'a mut [u32],
    broadcast_until: &'a mut u32,
}

impl Marks<'_> {
    fn neuron(&mut self, neuron: usize, due: u32) {
        let block = &mut self.input_until[neuron / LANES];
        *block = (*block).max(due);
    }
}

#[cfg(test)]
impl FastEngine {
    /// Run the portable build of the neuron loop, to check it against the wider builds.
    pub(crate) fn use_baseline_simd(&mut self) {
        self.simd = Simd::Baseline;
    }
}

/// Send the spikes of one pre population (local indices) through one projection.
fn fan_out(fanout: &Fanout, spikes: impl Iterator<Item = u32> + Clone, step: u32, populations: &mut [PopulationState]) {
    let due = |delay: u32| step + 1 + delay;
    match *fanout {
        Fanout::OneToOne { post, channel, weight, delay } => {
            let (ring, n, mut marks) = ring_of(populations, post, channel);
            let slot = ring.arrival(step, delay);
            let row = &mut ring.pending[slot * n..][..n];
            spikes.for_each(|i| {
                row[i as usize] += weight;
                if let Some(m) = &mut marks {
                    m.neuron(i as usize, due(delay));
                }
            });
        }
        Fanout::RingShift { post, channel, shift, size, weight, delay } => {
            let (ring, n, mut marks) = ring_of(populations, post, channel);
            let slot = ring.arrival(step, delay);
            let row = &mut ring.pending[slot * n..][..n];
            spikes.for_each(|i| {
                let j = i + shift;
                let target = (if j >= size { j - size } else { j }) as usize;
                row[target] += weight;
                if let Some(m) = &mut marks {
                    m.neuron(target, due(delay));
                }
            });
        }
        Fanout::AllToAll { post, channel, weight, delay, exclude_self, post_size } => {
            let (ring, n, marks) = ring_of(populations, post, channel);
            let slot = ring.arrival(step, delay);
            ring.broadcast[slot] += weight * spikes.clone().count() as i32;
            if let Some(m) = marks {
                *m.broadcast_until = (*m.broadcast_until).max(due(delay));
            }
            if exclude_self {
                let row = &mut ring.pending[slot * n..][..n];
                spikes.filter(|&i| i < post_size).for_each(|i| row[i as usize] -= weight);
            }
        }
        Fanout::List { post, channel, ref rows, ref synapses } => {
            let (ring, n, mut marks) = ring_of(populations, post, channel);
            for i in spikes {
                for s in &synapses[rows[i as usize] as usize..rows[i as usize + 1] as usize] {
                    let slot = ring.arrival(step, s.delay as u32);
                    ring.pending[slot * n + s.post as usize] += s.weight as i32;
                    if let Some(m) = &mut marks {
                        m.neuron(s.post as usize, due(s.delay as u32));
                    }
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

    /// Apply a live input (MODEL.md, "Live inputs") for a step that has not run yet. The input
    /// must be valid for the network (`s2_proto::live::check`).
    fn apply_input(&mut self, applied: &s2_proto::live::Applied) -> Result<(), LiveError> {
        use s2_proto::live::EngineInput;
        if applied.step < self.step {
            return Err(LiveError::Late { step: applied.step, next: self.step });
        }
        let name = applied.input.population();
        let index = self.topology.layout.names.iter().position(|n| n == name);
        let Some(PopulationState::Sources(sources)) = index.map(|p| &mut self.populations[p]) else {
            return Err(LiveError::NotASource(name.to_string()));
        };
        match &applied.input {
            EngineInput::Inject { neurons, .. } => sources.inject(applied.step, neurons),
            EngineInput::SetGenerators { generators, .. } => sources.set_generators(applied.step, generators),
        }
        Ok(())
    }
}

impl Engine for FastEngine {
    fn name(&self) -> &'static str {
        "fast"
    }

    fn step(&mut self) {
        let step = self.step;
        let topology = &*self.topology;
        self.fired.clear();
        for (p, (pop, state)) in topology.populations.iter().zip(&mut self.populations).enumerate() {
            self.fired_from[p] = self.fired.len();
            let base = topology.layout.offsets[p];
            match (pop, state) {
                (PopulationTopology::Neurons(params), PopulationState::Neurons(state)) => {
                    update(params, state, step, self.simd, base, &mut self.fired)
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

    fn apply(&mut self, input: &s2_proto::live::Applied) -> Result<(), LiveError> {
        self.apply_input(input)
    }
}
