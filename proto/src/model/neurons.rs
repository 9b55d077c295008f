//! Each neuron model's steps 4–6 (MODEL.md): the membrane of the lif family, `alif`'s
//! threshold adaptation, `izhikevich`, `lif_prob`'s draw, `qubo_neuron`'s noise and
//! `lif_cond`'s conductances.

use super::*;

/// Constant parameters of one neuron's membrane (or of several lanes of them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Membrane<L: Lanes = f32> {
    /// Firing threshold: the neuron spikes when the updated membrane is `>= theta`.
    pub theta: L,
    /// Membrane decay factor per step, in [0, 1].
    pub beta: L,
    /// Constant added to the membrane on every non-refractory step.
    pub bias: L,
    /// Membrane value after a spike where the reset does not subtract (+0 for `reset: zero`).
    pub v_reset: L,
    /// Steps the membrane is held after a spike.
    pub refractory: L::Count,
}

impl Membrane {
    /// Neuron `i`'s membrane parameters of `params`.
    pub fn of(params: &Params, i: usize) -> Membrane {
        Membrane {
            theta: params.theta.get(i),
            beta: params.beta.get(i),
            bias: params.bias.get(i),
            v_reset: params.reset_value(i),
            refractory: params.refractory.get(i),
        }
    }
}

/// Whether a population's spikes subtract the threshold (`reset: subtract`); the other modes
/// reset to [`Membrane::v_reset`].
pub fn subtracts(params: &Params) -> bool {
    params.reset == Reset::Subtract
}

/// Steps 4–6 of MODEL.md: refractory hold, membrane update `(beta·V + S) + B`, threshold test
/// `V >= theta`, reset (by subtraction in the lanes of `subtract`, else to `v_reset`) and
/// refractory counter. Returns whether the neuron spiked.
///
/// Written without branches on lanes so that the same operations run on vectors of them.
#[inline(always)]
pub fn membrane_step<L: Lanes>(
    m: &Membrane<L>,
    subtract: L::Mask,
    v: &mut L,
    refractory_left: &mut L::Count,
    drive: L,
) -> L::Mask {
    membrane_step_at::<L, true>(m, m.theta, subtract, v, refractory_left, drive, |_| true)
}

/// [`membrane_step`] where the caller knows whether any lane may subtract (`SUBTRACTS`): with
/// none, `subtract` is not read and `V − θ` not computed.
#[inline(always)]
pub fn membrane_step_known<L: Lanes, const SUBTRACTS: bool>(
    m: &Membrane<L>,
    subtract: L::Mask,
    v: &mut L,
    refractory_left: &mut L::Count,
    drive: L,
) -> L::Mask {
    membrane_step_at::<L, SUBTRACTS>(m, m.theta, subtract, v, refractory_left, drive, |_| true)
}

/// `lif_prob`'s steps 4–6: [`membrane_step`], but a neuron at or above its threshold spikes only
/// in the lanes `i` where `fires(i)` (its draw of the step, MODEL.md §2 `lif_prob`); the others
/// keep `V'`. Returns whether the neuron spiked.
#[inline(always)]
pub fn probabilistic_step<L: Lanes>(
    m: &Membrane<L>,
    subtract: L::Mask,
    v: &mut L,
    refractory_left: &mut L::Count,
    drive: L,
    fires: impl Fn(usize) -> bool,
) -> L::Mask {
    membrane_step_at::<L, true>(m, m.theta, subtract, v, refractory_left, drive, fires)
}

/// [`membrane_step_known`] against the threshold `threshold` in force this step, spiking only
/// in the lanes `gate` keeps of those that reach it.
#[inline(always)]
fn membrane_step_at<L: Lanes, const SUBTRACTS: bool>(
    m: &Membrane<L>,
    threshold: L,
    subtract: L::Mask,
    v: &mut L,
    refractory_left: &mut L::Count,
    drive: L,
    gate: impl Fn(usize) -> bool,
) -> L::Mask {
    let held = L::is_positive(*refractory_left);
    let updated = flush_subnormal(m.beta.mul(*v).add(drive).add(m.bias));
    let candidate = L::select(held, *v, updated);
    let spiked = L::and_each(L::and_not(held, candidate.ge(threshold)), gate);
    let reset =
        if SUBTRACTS { L::select(subtract, flush_subnormal(updated.sub(threshold)), m.v_reset) } else { m.v_reset };
    *v = L::select(spiked, reset, candidate);
    let counted = L::select_count(held, L::count_down(*refractory_left), L::splat_count(0));
    *refractory_left = L::select_count(spiked, m.refractory, counted);
    spiked
}

/// The threshold adaptation of `alif` neurons (MODEL.md §2, `alif`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Adaptation<L: Lanes = f32> {
    /// Decay of `a` per step, in [0, 1].
    pub decay: L,
    /// Rise of `a` at each spike.
    pub increment: L,
}

impl Adaptation {
    /// Neuron `i`'s adaptation parameters of `params`.
    pub fn of(params: &Params, i: usize) -> Adaptation {
        Adaptation { decay: params.alpha_adapt.get(i), increment: params.adapt_increment.get(i) }
    }
}

/// `alif`'s steps 4–6: the adaptation `a` decays, `flush(alpha_adapt · a)`; then
/// [`membrane_step`] against the threshold `theta ⊕ a`; a neuron that spiked has
/// `a = flush(a ⊕ adapt_increment)`. Returns whether the neuron spiked.
#[inline(always)]
pub fn adaptive_step<L: Lanes>(
    m: &Membrane<L>,
    k: &Adaptation<L>,
    subtract: L::Mask,
    v: &mut L,
    a: &mut L,
    refractory_left: &mut L::Count,
    drive: L,
) -> L::Mask {
    let decayed = flush_subnormal(k.decay.mul(*a));
    let spiked = membrane_step_at::<L, true>(m, m.theta.add(decayed), subtract, v, refractory_left, drive, |_| true);
    *a = L::select(spiked, flush_subnormal(decayed.add(k.increment)), decayed);
    spiked
}

/// The constants of `izhikevich` neurons (MODEL.md §2, `izhikevich`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Izhikevich<L: Lanes = f32> {
    /// Time scale of the recovery `u`.
    pub a: L,
    /// Sensitivity of `u` to `v`.
    pub b: L,
    /// `v` after a spike.
    pub c: L,
    /// Rise of `u` at a spike.
    pub d: L,
    /// Constant input current.
    pub bias: L,
}

impl Izhikevich {
    /// Neuron `i`'s constants of `params`.
    pub fn of(params: &Params, i: usize) -> Izhikevich {
        Izhikevich {
            a: params.a.get(i),
            b: params.b.get(i),
            c: params.c.get(i),
            d: params.d.get(i),
            bias: params.bias.get(i),
        }
    }

    /// The recovery `u` before step 0: `flush(b ⊗ v_init)`.
    pub fn initial_recovery<L: Lanes>(b: L, v_init: L) -> L {
        flush_subnormal(b.mul(v_init))
    }
}

/// The membrane value at which an `izhikevich` neuron spikes.
pub const IZHIKEVICH_PEAK: f32 = 30.0;

/// `izhikevich`'s steps 4–6 (MODEL.md §2): with `I = S ⊕ bias`, two half steps of 0.5 ms,
/// each `v = flush(v ⊕ 0.5 ⊗ (((((0.04 ⊗ v) ⊗ v) ⊕ (5 ⊗ v)) ⊕ 140) ⊖ u ⊕ I))` with the step's
/// first `u`; then `u = flush(u ⊕ a ⊗ ((b ⊗ v) ⊖ u))`; the neuron spikes iff `v ≥ 30`, and then
/// `v = c`, `u = flush(u ⊕ d)`. Returns whether the neuron spiked.
#[inline(always)]
pub fn izhikevich_step<L: Lanes>(k: &Izhikevich<L>, v: &mut L, u: &mut L, drive: L) -> L::Mask {
    let input = drive.add(k.bias);
    let recovery = *u;
    let half = |v: L| {
        let quadratic = L::splat(0.04).mul(v).mul(v).add(L::splat(5.0).mul(v)).add(L::splat(140.0));
        flush_subnormal(v.add(L::splat(0.5).mul(quadratic.sub(recovery).add(input))))
    };
    let stepped = half(half(*v));
    let recovered = flush_subnormal(recovery.add(k.a.mul(k.b.mul(stepped).sub(recovery))));
    let spiked = stepped.ge(L::splat(IZHIKEVICH_PEAK));
    *v = L::select(spiked, k.c, stepped);
    *u = L::select(spiked, flush_subnormal(recovered.add(k.d)), recovered);
    spiked
}

/// `qubo_neuron`'s steps 4–6 (MODEL.md §2), with `z` the neuron's standard normal draw of the
/// step ([`normal_draw`]): the noise `N = (0.1 ⊗ theta) ⊕ (theta ⊗ z)`, then
/// `V' = flush(((beta ⊗ V ⊖ 0.1 ⊗ S) ⊖ (0.15 ⊗ V) ⊗ ((V ⊗ V) ⊖ 1)) ⊕ N)`; the neuron spikes iff
/// `V' ≥ theta` and then resets by its population's `reset` (by subtraction in the lanes of
/// `subtract`). No refractory period, no bias. Returns whether the neuron spiked.
#[inline(always)]
pub fn qubo_step<L: Lanes>(m: &Membrane<L>, subtract: L::Mask, v: &mut L, drive: L, z: L) -> L::Mask {
    let noise = L::splat(0.1).mul(m.theta).add(m.theta.mul(z));
    let cubic = L::splat(0.15).mul(*v).mul(v.mul(*v).sub(L::splat(1.0)));
    let updated = flush_subnormal(m.beta.mul(*v).sub(L::splat(0.1).mul(drive)).sub(cubic).add(noise));
    let spiked = updated.ge(m.theta);
    let reset = L::select(subtract, flush_subnormal(updated.sub(m.theta)), m.v_reset);
    *v = L::select(spiked, reset, updated);
    spiked
}

/// The synapses of `lif_cond` neurons (MODEL.md §2, `lif_cond`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conductance<L: Lanes = f32> {
    /// Reversal potential of the excitatory channel.
    pub e_exc: L,
    /// Reversal potential of the inhibitory channel.
    pub e_inh: L,
    /// Conductance of one unit of the excitatory trace.
    pub g_unit_exc: L,
    /// Conductance of one unit of the inhibitory trace.
    pub g_unit_inh: L,
}

impl Conductance {
    /// Neuron `i`'s conductance parameters of `params`.
    pub fn of(params: &Params, i: usize) -> Conductance {
        Conductance {
            e_exc: params.e_exc.get(i),
            e_inh: params.e_inh.get(i),
            g_unit_exc: params.g_unit_exc.get(i),
            g_unit_inh: params.g_unit_inh.get(i),
        }
    }
}

/// `lif_cond`'s step 3 (MODEL.md §2): each trace times its unit is a conductance pulling the
/// membrane `v` (before the step's update) toward its reversal potential,
/// `S = flush(((g_unit_exc ⊗ S_exc) ⊗ (e_exc ⊖ V)) ⊕ ((g_unit_inh ⊗ S_inh) ⊗ (e_inh ⊖ V)))`.
/// Steps 4–6 are then [`membrane_step`]'s.
#[inline(always)]
pub fn conductance_drive<L: Lanes>(k: &Conductance<L>, v: L, exc: L, inh: L) -> L {
    let excitation = k.g_unit_exc.mul(exc).mul(k.e_exc.sub(v));
    let inhibition = k.g_unit_inh.mul(inh).mul(k.e_inh.sub(v));
    flush_subnormal(excitation.add(inhibition))
}

/// The rises' weights of `lif_alpha` neurons (MODEL.md §2, `lif_alpha`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlphaShape<L: Lanes = f32> {
    /// Weight of the excitatory rise in the drive.
    pub rise_exc: L,
    /// Weight of the inhibitory rise in the drive.
    pub rise_inh: L,
}

impl AlphaShape {
    /// Neuron `i`'s rise weights of `params`.
    pub fn of(params: &Params, i: usize) -> AlphaShape {
        AlphaShape { rise_exc: params.rise_exc.get(i), rise_inh: params.rise_inh.get(i) }
    }
}

/// `lif_alpha`'s step 2 for one channel (MODEL.md §2): the current rises from the rise before
/// the rise takes the step's input, `S = flush((α ⊗ S) ⊕ (α ⊗ R))`, then
/// `R = flush((α ⊗ R) ⊕ float(I))`.
#[inline(always)]
pub fn alpha_channel<L: Lanes>(alpha: L, current: &mut L, rise: &mut L, input: L::Input) {
    *current = flush_subnormal(alpha.mul(*current).add(alpha.mul(*rise)));
    *rise = decay_and_add(alpha, *rise, input);
}

/// `lif_alpha`'s step 3: `S = flush((S_exc ⊕ rise_exc ⊗ R_exc) ⊖ (S_inh ⊕ rise_inh ⊗ R_inh))`.
/// Steps 4–6 are then [`membrane_step`]'s.
#[inline(always)]
pub fn alpha_drive<L: Lanes>(k: &AlphaShape<L>, [exc, inh]: [L; 2], [rise_exc, rise_inh]: [L; 2]) -> L {
    flush_subnormal(exc.add(k.rise_exc.mul(rise_exc)).sub(inh.add(k.rise_inh.mul(rise_inh))))
}
