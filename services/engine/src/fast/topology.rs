//! A network compiled for the fast engine: each population's parameters by block, each
//! projection seen from its pre population, and the rings of pending input.

use super::*;

/// Connectivity and parameters of a network: immutable, shared by every copy in a batch.
pub(crate) struct Topology {
    pub layout: Layout,
    pub(super) populations: Vec<PopulationTopology>,
    /// Outgoing projections of each population.
    pub(super) outgoing: Vec<Vec<Fanout>>,
    /// The network compiled for the whole-network loop, where it is small enough and has no
    /// injected currents.
    pub(super) whole: Option<Wiring>,
    /// Each population's injected currents (empty for those without).
    pub(super) currents: Vec<currents::PopulationCurrents>,
}

pub(super) enum PopulationTopology {
    Neurons(Box<NeuronParams>),
    Sources { size: u32 },
}

/// Per-block parameters; when every neuron of the population shares every value (`uniform`),
/// each holds one entry, which the loop keeps in registers.
#[derive(Clone)]
pub(super) struct NeuronParams {
    pub(super) model: Model,
    pub(super) size: usize,
    pub(super) uniform: bool,
    /// Whether a spike subtracts the threshold (`reset: subtract`, for the whole population).
    pub(super) subtracts: bool,
    pub(super) membrane: Vec<Membrane<F8>>,
    /// Trace decays of the exc, inh and gain channels.
    pub(super) alpha: Vec<[F8; 3]>,
    /// `alif`'s threshold adaptation (empty for the other models).
    pub(super) adaptation: Vec<Adaptation<F8>>,
    /// `izhikevich`'s constants (empty for the other models).
    pub(super) izhikevich: Vec<Izhikevich<F8>>,
    /// `lif_cond`'s synapses (empty for the other models).
    pub(super) conductance: Vec<Conductance<F8>>,
    /// `lif_alpha`'s rise weights (empty for the other models).
    pub(super) alpha_shape: Vec<AlphaShape<F8>>,
    /// Per block, the model's second variable before step 0 (empty for the models that the
    /// classes stand for; zeros for `lif_prob`, which has none but runs the same loop).
    pub(super) second_init: Vec<F8>,
    /// `lif_prob`, `qubo_neuron`: its population's seed and (`lif_prob`) each neuron's draw
    /// threshold (empty for the other models).
    pub(super) chance: (u64, Vec<u64>),
    pub(super) v_init: Vec<F8>,
    /// Largest delay of the projections onto each channel.
    pub(super) max_delay: [u32; 3],
    /// Per block: every neuron has bias 0, so a neuron at rest with no input stays at rest.
    pub(super) can_rest: Vec<bool>,
    /// One neuron's parameters and initial membrane, where every neuron of the population starts
    /// alike and shares every parameter: the population then has a common state (see [`Common`]).
    pub(super) common: Option<(Membrane, [f32; 3], f32)>,
}

impl NeuronParams {
    /// The parameters of a population; one with injected currents (`driven`) is compiled as one
    /// whose neurons all differ and never rest, its biases changing from step to step.
    pub(super) fn new(model: Model, size: usize, p: &s2_proto::Params, driven: bool) -> Self {
        // Padding neurons of a non-uniform population never reach their threshold; those of a
        // uniform one are copies of the others (their spikes are never collected or sent).
        let mut values = Padded::new(blocks(size));
        values.set(0, size, model, p);
        let same = |values: &[f32]| values[..size].windows(2).all(|w| w[0].to_bits() == w[1].to_bits());
        let uniform =
            [&values.theta, &values.beta, &values.bias, &values.v_reset, &values.alpha_adapt, &values.adapt_increment]
                .into_iter()
                .chain(&values.alpha)
                .chain(&values.izhikevich)
                .chain(&values.conductance)
                .chain(&values.rise)
                .all(|v| same(v))
                && values.refractory[..size].windows(2).all(|w| w[0] == w[1])
                && !driven;
        let alike = same(&values.v_init);
        if uniform && alike {
            let first = values.v_init[0];
            values.v_init[size..].fill(first);
        }
        let used = if uniform { 1 } else { blocks(size) };
        let membrane = (0..used).map(|b| values.membrane(b, uniform)).collect();
        // The common state and the classes stand for the membranes of `membrane_step`.
        let (adaptive, lif_membrane) = (model == Model::Alif, model.definition().lif_membrane);
        let common = (uniform && alike && lif_membrane)
            .then(|| (Membrane::of(p, 0), values.alpha.each_ref().map(|a| a[0]), values.v_init[0]));
        NeuronParams {
            model,
            size,
            uniform,
            subtracts: model::subtracts(p),
            membrane,
            alpha: (0..used).map(|b| values.alpha(b, uniform)).collect(),
            adaptation: if adaptive { (0..used).map(|b| values.adaptation(b, uniform)).collect() } else { Vec::new() },
            izhikevich: if model == Model::Izhikevich {
                (0..used).map(|b| values.izhikevich(b, uniform)).collect()
            } else {
                Vec::new()
            },
            conductance: if model == Model::LifCond {
                (0..used).map(|b| values.conductance(b, uniform)).collect()
            } else {
                Vec::new()
            },
            alpha_shape: if model == Model::LifAlpha {
                (0..used).map(|b| values.alpha_shape(b, uniform)).collect()
            } else {
                Vec::new()
            },
            second_init: match model {
                Model::Izhikevich => (0..blocks(size))
                    .map(|b| {
                        let lanes_of = |v: &[f32]| F8(lanes(v, b, false));
                        Izhikevich::initial_recovery(lanes_of(&values.izhikevich[1]), lanes_of(&values.v_init))
                    })
                    .collect(),
                _ if !lif_membrane => vec![F8::splat(0.0); blocks(size)],
                _ => Vec::new(),
            },
            chance: match model {
                Model::LifProb => {
                    (p.seed, p.firing_prob.expand(size).into_iter().map(model::firing_threshold).collect())
                }
                _ => (p.seed, Vec::new()),
            },
            v_init: (0..blocks(size)).map(|b| F8(lanes(&values.v_init, b, false))).collect(),
            max_delay: [0; 3],
            can_rest: values.bias.chunks(WIDTH).map(|block| !driven && block.iter().all(|&b| b == 0.0)).collect(),
            common,
        }
    }
}

/// One projection seen from its pre population.
pub(super) enum Fanout {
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

/// One listed synapse: its post neuron, and its weight (at most 21 bits, `WeightFormat::Int21`)
/// and delay (3 bits) packed in one word, `weight << 3 | delay`: 8 bytes, as an int8 synapse
/// with its delay takes once aligned.
#[derive(Clone, Copy)]
pub(super) struct ListSynapse {
    pub(super) post: u32,
    pub(super) packed: i32,
}

impl ListSynapse {
    pub(super) fn new(post: u32, weight: i64, delay: u32) -> ListSynapse {
        ListSynapse { post, packed: (weight as i32) << 3 | delay as i32 }
    }

    #[inline(always)]
    pub(super) fn weight(self) -> i32 {
        self.packed >> 3
    }

    #[inline(always)]
    pub(super) fn delay(self) -> u32 {
        (self.packed & 7) as u32
    }
}

impl Topology {
    pub(crate) fn compile(network: &Network, injected: &[CurrentInjection]) -> Topology {
        let layout = Layout::of(network);
        let currents = currents::by_population(&layout, injected);
        let index = |name: &str| layout.names.iter().position(|n| n == name).unwrap();
        let mut populations: Vec<PopulationTopology> = network
            .populations
            .iter()
            .zip(&currents)
            .map(|(pop, injected)| {
                let size = pop.size as usize;
                let p = &pop.params;
                match pop.model {
                    Model::SpikeSource => PopulationTopology::Sources { size: pop.size },
                    model => {
                        PopulationTopology::Neurons(Box::new(NeuronParams::new(model, size, p, !injected.is_empty())))
                    }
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
                    let mut synapses = vec![ListSynapse::new(0, 0, 0); list.len()];
                    for s in list {
                        let at = &mut fill[s.pre as usize];
                        synapses[*at as usize] = ListSynapse::new(s.post, s.weight, s.delay);
                        *at += 1;
                    }
                    Fanout::List { post, channel, rows, synapses }
                }
            };
            outgoing[pre].push(fanout);
        }
        let whole = Wiring::compile(network, &layout).filter(|_| injected.is_empty());
        Topology { layout, populations, outgoing, whole, currents }
    }
}

/// Pending input of one channel of a population: an exact integer per neuron and slot, plus a
/// population-wide integer per slot for all-to-all connectors.
///
/// MODEL.md's ring has 8 slots; a channel whose projections have delays of at most `d` needs only
/// the next power of two ≥ d + 1 of them (step t's slot is emptied before step t's spikes land,
/// so a 0-delay channel needs one). Fewer slots keep the ring in L1 cache.
pub(super) struct Ring {
    /// Slot-major: block `b` of slot `s` is `pending[s * blocks + b]`.
    pub(super) pending: Vec<I8>,
    pub(super) broadcast: [i32; DELAY_SLOTS],
    /// Number of slots minus one.
    pub(super) mask: usize,
}

impl Ring {
    pub(super) fn new(blocks: usize, max_delay: u32) -> Ring {
        let slots = ring_slots(max_delay);
        Ring { pending: vec![I8([0; WIDTH]); blocks * slots], broadcast: [0; DELAY_SLOTS], mask: slots - 1 }
    }

    /// Slot consumed at `step` (MODEL.md's `t mod 8`, folded onto this ring).
    pub(super) fn current(&self, step: u32) -> usize {
        model::current_slot(step) & self.mask
    }

    /// Slot a spike of `step` with `delay` lands in.
    pub(super) fn arrival(&self, step: u32, delay: u32) -> usize {
        model::arrival_slot(step, delay) & self.mask
    }

    /// Add `weight` to neuron `neuron`'s input in `slot`.
    pub(super) fn add(&mut self, slot: usize, blocks: usize, neuron: usize, weight: i32) {
        self.pending[slot * blocks + neuron / WIDTH].0[neuron % WIDTH] += weight;
    }
}
