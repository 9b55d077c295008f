//! One block of eight neurons, as both neuron loops of the fast engine hold and update it (the
//! population loop of `fast/`, the whole-network loop of `whole.rs`): its state, its neurons'
//! parameters side by side, its input taken from a channel's ring row, and MODEL.md's steps 1–6
//! for it.

use crate::lanes::{C8, F8, I8, M8, WIDTH};
use s2_proto::model::{self, Adaptation, AlphaShape, Conductance, Izhikevich, Lanes, Membrane};
use s2_proto::Model;

/// The state of `WIDTH` neurons, side by side in memory: the loop touches one place per block.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Block {
    pub(crate) v: F8,
    pub(crate) left: C8,
    /// Exc, inh and gain; the channels the model lacks stay +0 and are never read.
    pub(crate) traces: [F8; 3],
    /// Which neurons spiked at the block's last update (bit i for neuron i of the block).
    pub(crate) spiked: u8,
}

/// Per-neuron parameters of neurons side by side, padded to whole blocks. Padding neurons have
/// theta +∞ and every other value 0 (whatever they do, their spikes are never collected).
pub(crate) struct Padded {
    pub(crate) theta: Vec<f32>,
    pub(crate) beta: Vec<f32>,
    pub(crate) bias: Vec<f32>,
    /// The value a spike resets to (+0 for `reset: zero`).
    pub(crate) v_reset: Vec<f32>,
    pub(crate) v_init: Vec<f32>,
    pub(crate) refractory: Vec<u32>,
    /// Whether a spike subtracts the threshold (`reset: subtract`).
    pub(crate) subtract: Vec<bool>,
    /// Trace decays of the exc, inh and gain channels (0 for the channels a model lacks).
    pub(crate) alpha: [Vec<f32>; 3],
    /// `alif`'s adaptation decay and increment (0 for the other models).
    pub(crate) alpha_adapt: Vec<f32>,
    pub(crate) adapt_increment: Vec<f32>,
    /// `izhikevich`'s a, b, c, d (0 for the other models).
    pub(crate) izhikevich: [Vec<f32>; 4],
    /// `lif_cond`'s e_exc, e_inh, g_unit_exc, g_unit_inh (0 for the other models).
    pub(crate) conductance: [Vec<f32>; 4],
    /// `lif_alpha`'s rise_exc, rise_inh (0 for the other models).
    pub(crate) rise: [Vec<f32>; 2],
}

impl Padded {
    /// `blocks` blocks of padding neurons.
    pub(crate) fn new(blocks: usize) -> Padded {
        let lanes = blocks * WIDTH;
        let zeros = || vec![0.0; lanes];
        Padded {
            theta: vec![f32::INFINITY; lanes],
            beta: zeros(),
            bias: zeros(),
            v_reset: zeros(),
            v_init: zeros(),
            refractory: vec![0; lanes],
            subtract: vec![false; lanes],
            alpha: [zeros(), zeros(), zeros()],
            alpha_adapt: zeros(),
            adapt_increment: zeros(),
            izhikevich: [zeros(), zeros(), zeros(), zeros()],
            conductance: [zeros(), zeros(), zeros(), zeros()],
            rise: [zeros(), zeros()],
        }
    }

    /// Neurons `at..at + size` take the parameters `p` of a population of `model`.
    pub(crate) fn set(&mut self, at: usize, size: usize, model: Model, p: &s2_proto::Params) {
        let span = at..at + size;
        let [a, b, c, d] = &mut self.izhikevich;
        let [e_exc, e_inh, g_unit_exc, g_unit_inh] = &mut self.conductance;
        let [rise_exc, rise_inh] = &mut self.rise;
        for (values, given) in [
            (&mut self.theta, &p.theta),
            (&mut self.beta, &p.beta),
            (&mut self.bias, &p.bias),
            (&mut self.v_init, &p.v_init),
            (&mut self.alpha_adapt, &p.alpha_adapt),
            (&mut self.adapt_increment, &p.adapt_increment),
            (a, &p.a),
            (b, &p.b),
            (c, &p.c),
            (d, &p.d),
            (e_exc, &p.e_exc),
            (e_inh, &p.e_inh),
            (g_unit_exc, &p.g_unit_exc),
            (g_unit_inh, &p.g_unit_inh),
            (rise_exc, &p.rise_exc),
            (rise_inh, &p.rise_inh),
        ] {
            values[span.clone()].copy_from_slice(&given.expand(size));
        }
        for i in 0..size {
            self.v_reset[at + i] = p.reset_value(i);
        }
        self.subtract[span.clone()].fill(model::subtracts(p));
        self.refractory[span.clone()].copy_from_slice(&p.refractory.expand(size));
        for receptor in model.receptors() {
            self.alpha[receptor.index()][span.clone()].copy_from_slice(&p.alpha(*receptor).expand(size));
        }
    }

    /// Block `b`'s membrane parameters: its neurons', or neuron 0's in every lane if `uniform`.
    pub(crate) fn membrane(&self, b: usize, uniform: bool) -> Membrane<F8> {
        let f8 = |values: &[f32]| F8(lanes(values, b, uniform));
        Membrane {
            theta: f8(&self.theta),
            beta: f8(&self.beta),
            bias: f8(&self.bias),
            v_reset: f8(&self.v_reset),
            refractory: C8(lanes(&self.refractory, b, uniform)),
        }
    }

    /// Block `b`'s lanes that subtract the threshold at a spike.
    pub(crate) fn subtract(&self, b: usize) -> M8 {
        M8(lanes(&self.subtract, b, false).map(|s| if s { u32::MAX } else { 0 }))
    }

    /// Block `b`'s trace decays, as [`Self::membrane`] reads them.
    pub(crate) fn alpha(&self, b: usize, uniform: bool) -> [F8; 3] {
        self.alpha.each_ref().map(|a| F8(lanes(a, b, uniform)))
    }

    /// Block `b`'s `izhikevich` constants, as [`Self::membrane`] reads them.
    pub(crate) fn izhikevich(&self, b: usize, uniform: bool) -> Izhikevich<F8> {
        let [a, b_, c, d] = self.izhikevich.each_ref().map(|values| F8(lanes(values, b, uniform)));
        Izhikevich { a, b: b_, c, d, bias: F8(lanes(&self.bias, b, uniform)) }
    }

    /// Block `b`'s `lif_cond` synapses, as [`Self::membrane`] reads them.
    pub(crate) fn conductance(&self, b: usize, uniform: bool) -> Conductance<F8> {
        let [e_exc, e_inh, g_unit_exc, g_unit_inh] = self.conductance.each_ref().map(|v| F8(lanes(v, b, uniform)));
        Conductance { e_exc, e_inh, g_unit_exc, g_unit_inh }
    }

    /// Block `b`'s `lif_alpha` rise weights, as [`Self::membrane`] reads them.
    pub(crate) fn alpha_shape(&self, b: usize, uniform: bool) -> AlphaShape<F8> {
        let [rise_exc, rise_inh] = self.rise.each_ref().map(|v| F8(lanes(v, b, uniform)));
        AlphaShape { rise_exc, rise_inh }
    }

    /// Block `b`'s threshold adaptation, as [`Self::membrane`] reads it.
    pub(crate) fn adaptation(&self, b: usize, uniform: bool) -> Adaptation<F8> {
        Adaptation {
            decay: F8(lanes(&self.alpha_adapt, b, uniform)),
            increment: F8(lanes(&self.adapt_increment, b, uniform)),
        }
    }
}

/// Block `b`'s lanes of per-neuron `values`, or value 0 in every lane if `uniform`.
pub(crate) fn lanes<T: Copy>(values: &[T], b: usize, uniform: bool) -> [T; WIDTH] {
    std::array::from_fn(|i| values[if uniform { 0 } else { b * WIDTH + i }])
}

/// Ring slots for input of delays up to `max_delay` (the fast engine's delay rings: MODEL.md's 8 slots folded onto the fewest that hold them).
pub(crate) fn ring_slots(max_delay: u32) -> usize {
    (max_delay as usize + 1).next_power_of_two()
}

/// Step 1 of MODEL.md for one block of one channel: its exact input this step, taken from the
/// ring, plus the population-wide part.
#[inline(always)]
fn take(row: &mut [I8], b: usize, broadcast: i32) -> I8 {
    let own = std::mem::replace(&mut row[b], I8([0; WIDTH]));
    I8(std::array::from_fn(|i| own.0[i] + broadcast))
}

/// Every channel's input for block `b` (zero for the channels the model lacks).
#[inline(always)]
pub(crate) fn take_all<const EXC: bool, const INH: bool, const GAIN: bool>(
    rows: &mut [&mut [I8]; 3],
    b: usize,
    broadcast: &[i32; 3],
) -> [I8; 3] {
    let none = I8([0; WIDTH]);
    let [exc, inh, gain] = rows;
    [
        if EXC { take(exc, b, broadcast[0]) } else { none },
        if INH { take(inh, b, broadcast[1]) } else { none },
        if GAIN { take(gain, b, broadcast[2]) } else { none },
    ]
}

/// MODEL.md's steps 2–3 for one block, given each channel's input: its traces, then its drive.
/// `EXC`, `INH`, `GAIN` say which channels the model has; with `TRACES` false (a quiet block)
/// the excitatory and inhibitory traces are +0, stay so, and are not computed.
#[inline(always)]
pub(crate) fn drive<const EXC: bool, const INH: bool, const GAIN: bool, const TRACES: bool>(
    model: Model,
    alpha: &[F8; 3],
    block: &mut Block,
    input: [I8; 3],
    (follows, common): (u8, &[F8; 3]),
) -> F8 {
    // Computed in locals, then stored: through the references the compiler reloads each trace.
    let [mut e, mut h, mut g] = block.traces;
    if EXC && TRACES {
        e = trace(alpha[0], e, input[0], follows & 1 != 0, common[0]);
    }
    if INH && TRACES {
        h = trace(alpha[1], h, input[1], follows & 2 != 0, common[1]);
    }
    if GAIN {
        g = trace(alpha[2], g, input[2], follows & 4 != 0, common[2]);
    }
    block.traces = [e, h, g];
    if TRACES {
        model::combine(model, e, h, g)
    } else {
        F8::splat(0.0)
    }
}

/// MODEL.md's steps 2–6 for one block, given each channel's input (see [`drive`]), the lanes
/// of `subtract` resetting by subtraction where `SUBTRACTS`. Returns which neurons spiked.
#[inline(always)]
pub(crate) fn update_block<
    const EXC: bool,
    const INH: bool,
    const GAIN: bool,
    const TRACES: bool,
    const SUBTRACTS: bool,
>(
    model: Model,
    membrane: &Membrane<F8>,
    alpha: &[F8; 3],
    block: &mut Block,
    input: [I8; 3],
    followed: (u8, &[F8; 3]),
    subtract: M8,
) -> u8 {
    let drive = drive::<EXC, INH, GAIN, TRACES>(model, alpha, block, input, followed);
    let (v, left) = (&mut block.v, &mut block.left);
    block.spiked = model::membrane_step_known::<F8, SUBTRACTS>(membrane, subtract, v, left, drive).bits();
    block.spiked
}

/// Step 2 of MODEL.md for one channel of a block: the common state's trace where the block
/// follows it, else computed.
#[inline(always)]
pub(crate) fn trace(alpha: F8, trace: F8, input: I8, follows: bool, common: F8) -> F8 {
    if follows {
        common
    } else {
        model::decay_and_add(alpha, trace, input)
    }
}
