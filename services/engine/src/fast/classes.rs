//! What the neuron loop knows of each block of a population: its class, the common state of
//! the neurons that had only population-wide input, and the population's state.

use super::*;

/// What the neuron loop knows of a block of `WIDTH` neurons after its last update, which decides
/// how much of MODEL.md's step it computes next. Each class is exact: what it skips would give
/// the values it keeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Class {
    /// V, the excitatory and inhibitory traces and the counters are all exactly 0, no neuron
    /// spiked, and every bias is 0: with no input of their own and no population-wide
    /// excitatory or inhibitory input, only the gain traces move (0·alpha + 0 is +0, the drive is
    /// +0, (beta·0 + 0) + 0 is +0, and 0 never reaches theta > 0).
    Rest,
    /// As `Quiet`, with every bias 0, every V below theta (or NaN) and no spike: the drive is +0
    /// and V only decays, `flush(beta·V)`, so no neuron can spike (see [`decay_membrane`]). Such
    /// a block is brought up to date only every [`DECAY_EVERY`] steps, all the decays at once
    /// (its gain trace with them, from the population-wide inputs kept meanwhile), and before
    /// anything else reads or changes it: the stored state is that after step
    /// `NeuronState::decayed_to`.
    Decaying,
    /// The excitatory and inhibitory traces and the counters are exactly 0: with no such input,
    /// the traces stay +0 and are not computed, and the drive is +0 (the gain trace is always
    /// finite, so +0·S_gain is ±0); the membrane and the gain trace are computed.
    Quiet,
    /// Anything else: MODEL.md's whole step.
    Active,
    /// Every neuron's state equals the population's common state, which stands for them: the
    /// block is not updated until input of its own reaches one of its neurons.
    Common,
}

/// Steps between two visits of a decaying block, which then does every decay since its last
/// (visiting a block costs more than a decay).
pub(super) const DECAY_EVERY: usize = 8;

/// The class lists: `Rest`, `Quiet`, `Active`, then one of `Decaying` per step modulo
/// [`DECAY_EVERY`], the step at which its blocks are brought up to date.
pub(super) const LISTS: usize = 3 + DECAY_EVERY;

impl Class {
    /// The list that holds block `b` of this class.
    pub(super) fn list(self, b: usize) -> usize {
        match self {
            Class::Rest => 0,
            Class::Quiet => 1,
            Class::Active => 2,
            Class::Decaying => 3 + b % DECAY_EVERY,
            Class::Common => unreachable!("common blocks are in no list"),
        }
    }

    /// The class whose blocks list `index` holds.
    pub(super) fn of_list(index: usize) -> Class {
        match index {
            0 => Class::Rest,
            1 => Class::Quiet,
            2 => Class::Active,
            _ => Class::Decaying,
        }
    }
}

/// The state of one neuron that has received only population-wide input since step 0, where a
/// population's neurons share every parameter and start alike. Neurons that have received
/// nothing else since the last time they equalled it, bit for bit, are still equal to it (the
/// same operations on the same values), so one scalar update per step stands for all of them:
/// in a winner-take-all population, the neurons that only feel the global inhibition.
#[derive(Debug, Clone, Copy)]
pub(super) struct Common {
    pub(super) v: f32,
    pub(super) traces: [f32; 3],
    pub(super) left: u32,
    pub(super) spiked: bool,
}

impl Common {
    /// The state of a block at rest (V, traces but gain, counter 0, no spike).
    pub(super) fn at_rest(&self) -> bool {
        (self.v.to_bits() | self.traces[0].to_bits() | self.traces[1].to_bits() | self.left) == 0 && !self.spiked
    }
}

pub(super) struct NeuronState {
    pub(super) blocks: Vec<Block>,
    pub(super) class: Vec<Class>,
    /// The blocks of each class but `Common` ([`Class::list`]), in no order; `place[b]` is b's
    /// index in its list.
    pub(super) listed: [Vec<u32>; LISTS],
    pub(super) place: Vec<u32>,
    /// A ring for each channel of the model; `None` for channels the model lacks.
    pub(super) rings: [Option<Ring>; 3],
    /// For each step modulo 8, the blocks with input of their own (on any channel) due then;
    /// bit s of `due_bits[b]` is set while b is in `due[s]`.
    pub(super) due: [Vec<u32>; DELAY_SLOTS],
    pub(super) due_bits: Vec<u8>,
    /// Per block: the last step at which it was updated for input of its own.
    pub(super) visited: Vec<u32>,
    /// Per decaying block: the step after which its stored state is.
    pub(super) decayed_to: Vec<u32>,
    /// The population-wide gain input of the last [`DECAY_EVERY`] steps (step s at s modulo
    /// it): what a decaying block's gain trace took meanwhile.
    pub(super) gain_input: [i32; DECAY_EVERY],
    /// Per block, bit c: the block's trace of channel c equals the common state's in every lane
    /// (set when the block is classed). Such a trace stays equal while the block gets only
    /// population-wide input (the same operations on the same values), so the lists copy the
    /// common trace instead of computing it.
    pub(super) follows: Vec<u8>,
    /// Class changes found during a step, applied after it.
    pub(super) moves: Vec<(u32, Class)>,
    /// Blocks in which some neuron spiked at the last step (without those the common state
    /// stands for).
    pub(super) fired: Vec<u32>,
    pub(super) common: Option<Common>,
    /// Whether the blocks are classed at all: in a population of a few blocks, finding what a
    /// block may skip costs more than skipping saves, so every block does the whole step. The
    /// classes stand for the lif family's membranes (`ModelDefinition::lif_membrane`): the
    /// other models' populations are never classed.
    pub(super) tracked: bool,
    /// Per block, the model's second variable: `alif`'s threshold adaptation, `izhikevich`'s
    /// recovery (zeros for `lif_prob`; empty for the lif family).
    pub(super) second: Vec<F8>,
    /// Per block, `lif_alpha`'s excitatory and inhibitory rises (empty for the other models).
    pub(super) rise: Vec<[F8; 2]>,
    /// A population with injected currents: its parameters with the step's biases.
    pub(super) driven: Option<Box<super::currents::Driven>>,
}

/// Steps between two classings of an active block (which costs about a third of its update).
pub(super) const RECLASS_ACTIVE_EVERY: usize = 8;

/// Populations of at most this many blocks are not classed (see `NeuronState::tracked`).
pub(super) const UNTRACKED_BLOCKS: usize = 8;

impl NeuronState {
    pub(super) fn new(params: &NeuronParams, untracked_blocks: usize) -> NeuronState {
        let n = blocks(params.size);
        let tracked = n > untracked_blocks && params.second_init.is_empty();
        let common = params.common.filter(|_| tracked).map(|(_, _, v_init)| Common {
            v: v_init,
            traces: [0.0; 3],
            left: 0,
            spiked: false,
        });
        let used = params.model.receptors();
        let start = if common.is_some() { Class::Common } else { Class::Active };
        let mut listed: [Vec<u32>; LISTS] = Default::default();
        if start == Class::Active {
            listed[Class::Active.list(0)] = (0..n as u32).collect();
        }
        NeuronState {
            blocks: params
                .v_init
                .iter()
                .map(|&v| Block { v, left: C8([0; WIDTH]), traces: [F8::splat(0.0); 3], spiked: 0 })
                .collect(),
            class: vec![start; n],
            listed,
            place: (0..n as u32).collect(),
            rings: Receptor::ALL.map(|r| used.contains(&r).then(|| Ring::new(n, params.max_delay[r.index()]))),
            due: Default::default(),
            due_bits: vec![0; n],
            visited: vec![u32::MAX; n],
            decayed_to: vec![0; n],
            gain_input: [0; DECAY_EVERY],
            follows: vec![0; n],
            moves: Vec::new(),
            fired: Vec::new(),
            common,
            tracked,
            second: params.second_init.clone(),
            rise: if params.model == Model::LifAlpha { vec![[F8::splat(0.0); 2]; n] } else { Vec::new() },
            driven: None,
        }
    }

    /// Neuron `i`'s membrane after step `last`.
    pub(super) fn voltage(&self, params: &NeuronParams, i: usize, last: u32) -> f32 {
        let (b, lane) = (i / WIDTH, i % WIDTH);
        let v = self.blocks[b].v.0[lane];
        match (self.class[b], &self.common) {
            (Class::Common, Some(common)) => common.v,
            (Class::Decaying, _) => {
                let beta = params.membrane[if params.uniform { 0 } else { b }].beta.0[lane];
                decayed(beta, v, last - self.decayed_to[b])
            }
            _ => v,
        }
    }

    /// Block `b` changes class to `class`.
    pub(super) fn reclassify(&mut self, b: u32, class: Class) {
        let old = self.class[b as usize];
        if old == class {
            return;
        }
        if old != Class::Common {
            let list = &mut self.listed[old.list(b as usize)];
            let at = self.place[b as usize] as usize;
            list.swap_remove(at);
            if let Some(&moved) = list.get(at) {
                self.place[moved as usize] = at as u32;
            }
        }
        if class != Class::Common {
            let list = &mut self.listed[class.list(b as usize)];
            self.place[b as usize] = list.len() as u32;
            list.push(b);
        }
        self.class[b as usize] = class;
    }
}
