//! The whole-network loop, for networks of a few blocks: the neurons of every neuron population
//! side by side in one array of blocks, and every synapse gathered, per pre neuron, delay and
//! target block, into one table of eight-lane weights. A step is then one loop over the blocks
//! and one over the spikes, with nothing done per population or per projection: in the
//! population loop of `fast/` that fixed work is most of a small network's step.
//!
//! Lanes of one block may belong to different populations and models. Every lane runs the
//! formula of the network's widest model (`lif_gated` where models are mixed), with constants
//! that make it the lane's own model bit for bit: a `lif` lane's gain trace is 1 for ever
//! (alpha 1, no input: `1·1 + 0` is 1), and `e·1` is `e` for every `e`; a `lif_gain` lane's
//! inhibitory trace is +0 for ever, and `x − (+0)` is `x` but for `x = −0`, which the flush
//! makes +0 either way.

use crate::block::{lanes, ring_slots, take_all, update_block, Block, Padded};
use crate::lanes::{Simd, C8, F8, I8, M8, WIDTH};
use crate::Layout;
use s2_proto::model::{self, Lanes, Membrane, DELAY_SLOTS};
use s2_proto::{Connector, Model, Network, Receptor};

/// Networks whose neuron populations fill at most this many blocks run the whole-network loop,
/// whose spike flags for a step are then one `u128` (at 16 blocks, the sequence generator's
/// N = 16, it is still faster than the population loop).
pub(crate) const MAX_BLOCKS: usize = 16;
const _: () = assert!(MAX_BLOCKS * WIDTH <= u128::BITS as usize);

/// Most synapses (and neurons, sources included) a whole-network wiring holds, counted before
/// any is expanded: the table stays a few hundred KiB at most.
const MAX_SYNAPSES: u64 = 1 << 14;

/// A network compiled for the whole-network loop: immutable, shared by every copy in a batch.
pub(crate) struct Wiring {
    /// The formula every lane runs (see the module's comment).
    formula: Model,
    /// Whether some lane's reset subtracts the threshold, and which lanes of each block do.
    subtracts: bool,
    subtract: Vec<M8>,
    membrane: Vec<Membrane<F8>>,
    /// Trace decays of the exc, inh and gain channels.
    alpha: Vec<[F8; 3]>,
    initial: Vec<Block>,
    /// Index in the array of neuron 0 of each population; `None` for spike sources.
    first: Vec<Option<usize>>,
    spans: Vec<Span>,
    /// The targets of global id g are `targets[from[g]..from[g + 1]]`, each with its weights.
    from: Vec<u32>,
    targets: Vec<Target>,
    weights: Vec<I8>,
    /// Ring slots minus one.
    mask: usize,
}

/// The network's populations in order, neighbouring neuron populations as one: the order in
/// which a step lists its spikes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Span {
    /// Neurons `first..first + size` of the array, global ids from `base`.
    Neurons { first: usize, size: usize, base: u32 },
    /// The spike-source population `population`, global ids from `base`.
    Sources { population: usize, base: u32 },
}

/// Where one pre neuron's synapses of one delay land: `at` is `channel · blocks + block`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
struct Target {
    delay: u32,
    at: u32,
}

impl Wiring {
    /// The whole-network form of `network`, if it is small enough (see [`MAX_BLOCKS`]).
    pub(crate) fn compile(network: &Network, layout: &Layout) -> Option<Wiring> {
        let neurons = network.populations.iter().filter(|p| p.model != Model::SpikeSource);
        let sizes: u64 = neurons.clone().map(|p| p.size as u64).sum();
        let blocks = sizes.div_ceil(WIDTH as u64) as usize;
        if blocks == 0 || blocks > MAX_BLOCKS || layout.total() as u64 > MAX_SYNAPSES {
            return None;
        }
        let index = |name: &str| layout.names.iter().position(|n| n == name).expect("validated names");
        let synapses: u64 = network
            .projections
            .iter()
            .map(|proj| {
                let size = |name: &str| layout.size(index(name)) as u64;
                match &proj.connector {
                    Connector::OneToOne(_) | Connector::RingShift(_) => size(&proj.pre),
                    Connector::AllToAll(_) => size(&proj.pre) * size(&proj.post),
                    Connector::List(list) => list.len() as u64,
                }
            })
            .sum();
        if synapses > MAX_SYNAPSES {
            return None;
        }
        // One formula stands for every lane only among the lif family.
        if neurons.clone().any(|p| !p.model.definition().lif_membrane) {
            return None;
        }
        let mut models = neurons.map(|p| p.model);
        let one = models.next()?;
        let formula = if models.all(|m| m == one) { one } else { Model::LifGated };

        // Per-lane parameters (see `Padded` for the padding lanes).
        let mut values = Padded::new(blocks);
        let mut gain = vec![0.0f32; blocks * WIDTH];
        let mut first = Vec::with_capacity(network.populations.len());
        let mut spans = Vec::new();
        let mut next = 0;
        for (population, pop) in network.populations.iter().enumerate() {
            let base = layout.offsets[population];
            if pop.model == Model::SpikeSource {
                first.push(None);
                spans.push(Span::Sources { population, base });
                continue;
            }
            let n = pop.size as usize;
            match spans.last_mut() {
                Some(Span::Neurons { size, base: from, .. }) if *from + *size as u32 == base => *size += n,
                _ => spans.push(Span::Neurons { first: next, size: n, base }),
            }
            values.set(next, n, pop.model, &pop.params);
            if formula.receptors().contains(&Receptor::Gain) && !pop.model.receptors().contains(&Receptor::Gain) {
                values.alpha[Receptor::Gain.index()][next..next + n].fill(1.0);
                gain[next..next + n].fill(1.0);
            }
            first.push(Some(next));
            next += n;
        }
        let initial = (0..blocks)
            .map(|b| Block {
                v: F8(lanes(&values.v_init, b, false)),
                left: C8([0; WIDTH]),
                traces: [F8::splat(0.0), F8::splat(0.0), F8(lanes(&gain, b, false))],
                spiked: 0,
            })
            .collect();

        // Every synapse as (pre global id, target, lane, weight), then summed per target.
        let mut expanded: Vec<(u32, Target, usize, i32)> = Vec::with_capacity(synapses as usize);
        let mut max_delay = 0;
        for proj in &network.projections {
            let (pre, post) = (index(&proj.pre), index(&proj.post));
            let (base, post_first) = (layout.offsets[pre], first[post].expect("projections target neurons"));
            let (n_pre, n_post) = (layout.size(pre), layout.size(post));
            let channel = proj.receptor.index();
            proj.connector.for_each_synapse(n_pre, n_post, |i, j, weight, delay| {
                let flat = post_first + j as usize;
                let at = (channel * blocks + flat / WIDTH) as u32;
                max_delay = max_delay.max(delay);
                expanded.push((base + i, Target { delay, at }, flat % WIDTH, weight as i32));
            });
        }
        expanded.sort_unstable_by_key(|&(pre, target, _, _)| (pre, target));
        let mut from = vec![0u32; layout.total() as usize + 1];
        let (mut targets, mut weights) = (Vec::new(), Vec::new());
        for (k, &(pre, target, lane, weight)) in expanded.iter().enumerate() {
            if k == 0 || (expanded[k - 1].0, expanded[k - 1].1) != (pre, target) {
                targets.push(target);
                weights.push(I8([0; WIDTH]));
                from[pre as usize + 1] += 1;
            }
            // Exact: a partial sum of one neuron's fan-in, which validation bounds within i32.
            weights.last_mut().expect("pushed above").0[lane] += weight;
        }
        for g in 0..layout.total() as usize {
            from[g + 1] += from[g];
        }
        Some(Wiring {
            formula,
            subtracts: values.subtract.contains(&true),
            subtract: (0..blocks).map(|b| values.subtract(b)).collect(),
            membrane: (0..blocks).map(|b| values.membrane(b, false)).collect(),
            alpha: (0..blocks).map(|b| values.alpha(b, false)).collect(),
            initial,
            first,
            spans,
            from,
            targets,
            weights,
            mask: ring_slots(max_delay) - 1,
        })
    }

    /// Index in the array of neuron 0 of population `population`, `None` for a spike source.
    pub(crate) fn first(&self, population: usize) -> Option<usize> {
        self.first[population]
    }

    /// The populations in the order of a step's spikes.
    pub(crate) fn spans(&self) -> &[Span] {
        &self.spans
    }
}

/// The state of a network run by the whole-network loop.
pub(crate) struct WholeState {
    blocks: Vec<Block>,
    /// Bit i: neuron i of the array spiked at the last step.
    spiked: u128,
    /// Pending input, slot-major: `pending[slot · 3 · blocks + channel · blocks + block]`.
    pending: Vec<I8>,
}

impl WholeState {
    pub(crate) fn new(wiring: &Wiring) -> WholeState {
        let slots = wiring.mask + 1;
        WholeState {
            blocks: wiring.initial.clone(),
            spiked: 0,
            pending: vec![I8([0; WIDTH]); slots * 3 * wiring.initial.len()],
        }
    }

    /// The membrane of the neuron at `flat` in the array.
    pub(crate) fn voltage(&self, flat: usize) -> f32 {
        self.blocks[flat / WIDTH].v.0[flat % WIDTH]
    }

    /// MODEL.md's steps 1–6 for every neuron. Returns whether any spiked.
    pub(crate) fn update(&mut self, wiring: &Wiring, step: u32, simd: Simd) -> bool {
        self.spiked = simd.run(
            #[inline(always)]
            || match (wiring.formula, wiring.subtracts) {
                (Model::Lif, false) => self.update_with::<true, true, false, false>(Model::Lif, wiring, step),
                (Model::Lif, true) => self.update_with::<true, true, false, true>(Model::Lif, wiring, step),
                (Model::LifGain, false) => self.update_with::<true, false, true, false>(Model::LifGain, wiring, step),
                (Model::LifGain, true) => self.update_with::<true, false, true, true>(Model::LifGain, wiring, step),
                (Model::LifGated, false) => self.update_with::<true, true, true, false>(Model::LifGated, wiring, step),
                (Model::LifGated, true) => self.update_with::<true, true, true, true>(Model::LifGated, wiring, step),
                (
                    Model::SpikeSource
                    | Model::Alif
                    | Model::Izhikevich
                    | Model::LifProb
                    | Model::QuboNeuron
                    | Model::LifCond
                    | Model::LifAlpha,
                    _,
                ) => {
                    unreachable!("the formula is a membrane model's without adaptation")
                }
            },
        );
        self.spiked != 0
    }

    #[inline(always)]
    fn update_with<const EXC: bool, const INH: bool, const GAIN: bool, const SUBTRACTS: bool>(
        &mut self,
        formula: Model,
        wiring: &Wiring,
        step: u32,
    ) -> u128 {
        let n = self.blocks.len();
        let slot = model::current_slot(step) & wiring.mask;
        let row = &mut self.pending[slot * 3 * n..(slot + 1) * 3 * n];
        let (exc, rest) = row.split_at_mut(n);
        let (inh, gain) = rest.split_at_mut(n);
        let none = (0, &[F8::splat(0.0); 3]);
        let mut spiked = [0u8; MAX_BLOCKS];
        let mut rows = [exc, inh, gain];
        let parameters = wiring.membrane.iter().zip(&wiring.alpha).zip(&wiring.subtract);
        // `n` blocks, at most MAX_BLOCKS: said to the compiler, which then drops the index tests
        // of the rows and the flags.
        let blocks = self.blocks.iter_mut().zip(parameters).enumerate().take(n.min(MAX_BLOCKS));
        for (b, (block, ((membrane, alpha), &subtract))) in blocks {
            let input = take_all::<EXC, INH, GAIN>(&mut rows, b, &[0; 3]);
            spiked[b] =
                update_block::<EXC, INH, GAIN, true, SUBTRACTS>(formula, membrane, alpha, block, input, none, subtract);
        }
        u128::from_le_bytes(spiked)
    }

    /// Append `base + i` for each neuron `first + i` of the array (`i < size`) that spiked at
    /// the last step, ascending.
    pub(crate) fn spikes(&self, first: usize, size: usize, base: u32, out: &mut Vec<u32>) {
        let mut left = (self.spiked >> first) & (u128::MAX >> (u128::BITS as usize - size));
        while left != 0 {
            out.push(base + left.trailing_zeros());
            left &= left - 1;
        }
    }

    /// MODEL.md's step 7 for the step's spikes (global ids). Plain code: the vector builds'
    /// entry costs more than their wider adds save on a few targets.
    pub(crate) fn fan_out(&mut self, wiring: &Wiring, fired: &[u32], step: u32) {
        if fired.is_empty() {
            return;
        }
        let stride = 3 * self.blocks.len();
        // Where each delay's slot begins in `pending` for this step's spikes.
        let rows: [usize; DELAY_SLOTS] =
            std::array::from_fn(|delay| (model::arrival_slot(step, delay as u32) & wiring.mask) * stride);
        for &g in fired {
            let range = wiring.from[g as usize] as usize..wiring.from[g as usize + 1] as usize;
            for (target, weights) in wiring.targets[range.clone()].iter().zip(&wiring.weights[range]) {
                let pending = &mut self.pending[rows[target.delay as usize % DELAY_SLOTS] + target.at as usize];
                *pending = I8(std::array::from_fn(|i| pending.0[i] + weights.0[i]));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A network of a source population of `sources` and a `lif` one of `neurons`, the first
    /// projecting all-to-all onto the second if `connected`.
    fn wiring(sources: u32, neurons: u32, connected: bool) -> Option<Wiring> {
        let projection = r#"{"pre":"s","post":"a","receptor":"exc","connector":{"all_to_all":{"weight":1,"delay":0}}}"#;
        let text = format!(
            r#"{{"format":1,"network":{{"populations":[
                {{"name":"s","size":{sources},"model":"spike_source"}},
                {{"name":"a","size":{neurons},"model":"lif"}}],
              "projections":[{}]}},"run":{{"steps":1}}}}"#,
            if connected { projection } else { "" }
        );
        let job = s2_proto::codec::job_from_json(&text).unwrap();
        Wiring::compile(&job.network, &Layout::of(&job.network))
    }

    /// The loop's cost is bounded before anything is expanded: by its blocks of neurons, its
    /// synapses and its neurons with the sources; past a bound the network runs by population.
    #[test]
    fn only_networks_within_the_bounds_run_the_whole_network_loop() {
        assert!(wiring(1, (MAX_BLOCKS * WIDTH) as u32, true).is_some());
        assert!(wiring(1, (MAX_BLOCKS * WIDTH) as u32 + 1, true).is_none());
        assert!(wiring(128, 128, true).is_some(), "16,384 synapses");
        assert!(wiring(129, 128, true).is_none(), "16,512 synapses");
        assert!(wiring(16_000, 8, false).is_some());
        assert!(wiring(17_000, 8, false).is_none(), "more neurons than the bound");
    }
}
